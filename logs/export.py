"""Out of a log, for other tools: MAVLink tlogs, CSV tables, and MCAP copies (recovered, or on the epoch).

    sel = Selection(vehicles=frozenset({1}), start_s=10, end_s=60)
    write_tlog("fleet.mcap", "fleet.tlog", sel)         # pymavlink, MAVExplorer, mavlogdump.py
    write_csv("fleet.mcap", "csv/", sel, types={"ATTITUDE", "state"})
    copy_mcap("cut.mcap", "whole.mcap")                  # `logs recover`: complete and indexed
    copy_mcap("fleet.mcap", "epoch.mcap", epoch=True)    # log times on the wall clock of the run

A tlog is what MAVProxy and QGroundControl write: per frame, a big-endian uint64 timestamp in
microseconds, then the frame's bytes (pymavlink mavutil.mavlogfile reads it). Times are the
recorded log times: simulation time since boot, or with `epoch` the run's wall-clock start plus
that. Every writer writes to a temporary file beside its output and renames it when done, so an
error never leaves half a file under the output's name.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import re
import struct
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.mavlink_frames import Frame, split_frames
from mavfleet.logs.reader import LogReader, ReadReport
from mavfleet.logs.spec_checks import Setting as S
from mavfleet.logs.spec_checks import SettingError

FRAME_TOPIC = re.compile(r"^/vehicle(\d+)/mavlink/([^/]+)/(in|out)$")
VEHICLE_OF = re.compile(r"^/(?:formation/)?vehicle(\d+)(?:/|$)")
LINK_PREFERENCE = ("gcs", "api", "tcp")  # the link a ground station would have seen, first
JSON_KINDS = {"state": "/state", "location": "/location", "pose": "/pose", "events": "/events"}


class ExportError(SettingError):
    """Bad input to an export or a replay: the message names the setting (a parameter) and why."""


@dataclass(frozen=True)
class Selection:
    """Which vehicles (sysids; None: all) and which log times (s since boot; None: open) to take."""

    vehicles: frozenset[int] | None = None
    start_s: float | None = None
    end_s: float | None = None

    def __post_init__(self) -> None:
        if self.start_s is not None and self.end_s is not None and self.start_s > self.end_s:
            raise ExportError(S("start_s"), f" {self.start_s:g} s is after ", S("end_s"), f" {self.end_s:g} s")
        for name in ("start_s", "end_s"):
            v = getattr(self, name)
            if v is not None and v < 0:
                raise ExportError(f"--{name[:-2]} {v:g} s: log times start at 0")

    def vehicle_ok(self, topic: str) -> bool:
        m = VEHICLE_OF.match(topic)
        return self.vehicles is None or m is None or int(m.group(1)) in self.vehicles

    def time_ok(self, t_ns: int) -> bool:
        t = t_ns * 1e-9
        return (self.start_s is None or t >= self.start_s) and (self.end_s is None or t <= self.end_s)

    def check_vehicles(self, present: set[int], path: Path) -> None:
        """An ExportError if a requested vehicle is not in the log."""
        if self.vehicles is not None and not self.vehicles <= present:
            missing = ", ".join(str(v) for v in sorted(self.vehicles - present))
            have = ", ".join(str(v) for v in sorted(present)) or "none"
            raise ExportError(f"{path}: no vehicle {missing} in this log (it has {have})")


@dataclass(frozen=True, slots=True)
class TimedFrame:
    time_ns: int
    sysid: int  # the vehicle whose link carried it (the frame's own sysid may differ on "in")
    link: str
    direction: str
    frame: Frame


def recorded_frames(
    path: str | Path, sel: Selection = Selection(), directions: tuple[str, ...] = ("out",), link: str | None = None
) -> tuple[list[TimedFrame], ReadReport]:
    """The selected vehicles' MAVLink frames in log-time order, one link per vehicle.

    `link` names the link; by default each vehicle's first of LINK_PREFERENCE that was recorded.
    """
    log = LogReader(path)
    by_link: dict[tuple[int, str], list[TimedFrame]] = {}
    present: set[int] = set()

    def wanted(topic: str) -> bool:
        m = VEHICLE_OF.match(topic)
        if m:
            present.add(int(m.group(1)))
        f = FRAME_TOPIC.match(topic)
        return bool(f) and f.group(3) in directions and sel.vehicle_ok(topic)

    for m in log.messages(wanted):
        if not sel.time_ok(m.log_time_ns):
            continue
        sysid_text, link_name, direction = FRAME_TOPIC.match(m.topic).groups()
        sysid = int(sysid_text)
        bucket = by_link.setdefault((sysid, link_name), [])
        bucket.extend(TimedFrame(m.log_time_ns, sysid, link_name, direction, f) for f in split_frames(m.data))
    sel.check_vehicles(present, Path(path))
    chosen: list[TimedFrame] = []
    for sysid in sorted({s for s, _ in by_link}):
        links = {name for s, name in by_link if s == sysid}
        if link is not None:
            if link not in links:
                raise ExportError(f"{path}: vehicle {sysid} has no link {link!r} recorded (it has {sorted(links)})")
            name = link
        else:
            name = next((n for n in LINK_PREFERENCE if n in links), sorted(links)[0])
        chosen.extend(by_link[(sysid, name)])
    chosen.sort(key=lambda f: f.time_ns)  # stable: frames of one datagram keep their order
    return chosen, log.report


def epoch_offset_ns(log: LogReader | dict, path: Path) -> int:
    """The run's wall-clock start (ns since 1970), from the log's `mavfleet` metadata."""
    meta = log if isinstance(log, dict) else log.metadata
    start = meta.get("mavfleet", {}).get("wall_clock_start_ns")
    if start is None:
        raise ExportError(f"{path}: the log records no wall-clock start (recorded before logs kept it)")
    return int(start)


# -- writers --------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_output(path: Path, mode: str = "wb") -> Iterator:
    """A temporary file beside `path`, renamed to it only if the block succeeds."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ExportError(f"{path}: no such folder {folder}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=folder)
    except OSError as exc:
        raise ExportError(f"{path}: cannot write in {folder}: {exc.strerror}") from None
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"newline": ""})) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_tlog(
    src: str | Path,
    dst: str | Path,
    sel: Selection = Selection(),
    types: set[str] | None = None,
    with_incoming: bool = False,
    epoch: bool = False,
    link: str | None = None,
) -> tuple[int, ReadReport]:
    """The selected frames as a tlog; returns how many frames it holds, and the read's report."""
    names = _message_names() if types else {}
    unknown = sorted(t for t in types or () if t not in set(names.values()))
    if unknown:
        raise ExportError(
            S("types"), f": no MAVLink message {', '.join(unknown)} (names as in the spec, e.g. ATTITUDE)"
        )
    frames, report = recorded_frames(src, sel, ("out", "in") if with_incoming else ("out",), link)
    offset_ns = epoch_offset_ns(LogReader(src).read_metadata(), Path(src)) if epoch else 0
    pack = struct.Struct(">Q").pack
    n = 0
    with atomic_output(Path(dst)) as f:
        for tf in frames:
            if types and names.get(tf.frame.msgid) not in types:
                continue
            f.write(pack((tf.time_ns + offset_ns) // 1000))
            f.write(tf.frame.data)
            n += 1
    return n, report


def write_csv(
    src: str | Path, folder: str | Path, sel: Selection = Selection(), types: set[str] | None = None
) -> tuple[list[Path], ReadReport]:
    """One CSV per vehicle and MAVLink message type (vehicle1_ATTITUDE.csv) and per JSON channel
    (vehicle1_state.csv, formation_vehicle1.csv); `time_s` first (log time), arrays split into
    columns (position_ned_m_0, ...). `types` filters by message name or channel kind (state,
    location, pose, events, formation)."""
    from pymavlink.dialects.v20 import common as mavlink

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{folder}: cannot make the output folder: {exc.strerror}") from None
    if not os.access(folder, os.W_OK):
        raise ExportError(f"{folder}: the output folder is not writable")
    tables: dict[str, list[dict]] = {}
    parsers: dict[int, mavlink.MAVLink] = {}
    frames, report = recorded_frames(src, sel)
    for tf in frames:
        parser = parsers.setdefault(tf.sysid, _parser(mavlink))
        try:
            msgs = parse_buffer(tf.frame.data, parser)
        except mavlink.MAVError:
            continue
        for msg in msgs:
            name = msg.get_type()
            if name == "BAD_DATA" or (types and name not in types):
                continue
            row = {"time_s": tf.time_ns * 1e-9}
            row.update(_flat({k: getattr(msg, k) for k in msg.get_fieldnames()}))
            tables.setdefault(f"vehicle{tf.sysid}_{name}", []).append(row)
    for table, topic_time, data in _json_rows(src, sel, types):
        row = {"time_s": topic_time * 1e-9}
        row.update(_flat(data))
        tables.setdefault(table, []).append(row)
    written = []
    for table, rows in sorted(tables.items()):
        out = folder / f"{table}.csv"
        columns = list(dict.fromkeys(k for r in rows for k in r))
        with atomic_output(out, "w") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(rows)
        written.append(out)
    return written, report


def _json_rows(src, sel: Selection, types: set[str] | None) -> Iterator[tuple[str, int, dict]]:
    def kind_of(topic: str) -> str | None:
        if topic.startswith("/formation/vehicle"):
            return "formation"
        return next((k for k, suffix in JSON_KINDS.items() if topic.endswith(suffix)), None)

    def wanted(topic: str) -> bool:
        kind = kind_of(topic)
        return kind is not None and sel.vehicle_ok(topic) and (not types or kind in types)

    for m in LogReader(src).messages(wanted):
        if sel.time_ok(m.log_time_ns):
            table = m.topic.strip("/").replace("/", "_")
            yield table, m.log_time_ns, m.decode()


def _flat(fields: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in fields.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "_"))
        elif isinstance(v, (list, tuple)):
            if all(not isinstance(x, (dict, list)) for x in v):
                out.update({f"{key}_{i}": x for i, x in enumerate(v)})
            else:
                out[key] = json.dumps(v)
        elif isinstance(v, bytes):
            out[key] = v.hex()
        else:
            out[key] = v
    return out


def _parser(mavlink):
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return p


def _message_names() -> dict[int, str]:
    from pymavlink.dialects.v20 import common as mavlink

    return {msgid: cls.msgname for msgid, cls in mavlink.mavlink_map.items()}


def copy_mcap(
    src: str | Path, dst: str | Path, epoch: bool = False, keep: Callable[[str, int], bool] | None = None
) -> tuple[int, ReadReport]:
    """Every readable record of `src` into a complete, indexed `dst` (what `logs recover` writes);
    with `epoch`, log and publish times move to the run's wall clock (the messages keep simulation
    time inside). `keep(topic, log_time_ns)` filters messages."""
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.writer import CompressionType, Writer

    log = LogReader(src)
    offset = epoch_offset_ns(log.read_metadata(), Path(src)) if epoch else 0
    n = 0
    with atomic_output(Path(dst)) as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="mavfleet")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for record in log.records():
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0), record.metadata
                )
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Message):
                topic = log.channels[record.channel_id].topic
                if keep is not None and not keep(topic, record.log_time):
                    continue
                writer.add_message(channel_ids[record.channel_id], record.log_time + offset, record.data,
                                   record.publish_time + offset, record.sequence)  # fmt: skip
                n += 1
        writer.finish()
    return n, log.report
