"""The MCAP recorder: raw MAVLink frames, ground truth and events of any number of vehicles.

    rec = McapRecorder("fleet.mcap")
    rec.frame(time_us, sysid, "api", "out", data)
    rec.state(time_us, sysid, state_dict)
    rec.event(time_us, sysid, severity, text)
    rec.write(("frame", time_us, sysid, "api", "out", data))   # any of these as a record (RECORD_KINDS)
    rec.close()

Chunks are zstd-compressed and flushed to the file at least once a second of log time, so
a process killed without warning leaves a file readable up to its last second. Log times
are simulation time (ns since boot); the only wall clock in the file is the run's start, in
the `mavfleet` metadata record (`wall_clock_start_ns`), for `logs export --epoch`.

Given the shared frame's origin, the recorder also writes a foxglove.FrameTransform from the
shared frame to each vehicle's home frame (1 Hz), so Foxglove's 3D panel shows the fleet together.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata as package_metadata
from pathlib import Path

from mcap.records import Channel, Schema

from mavfleet.logs import foxglove_codec, schemas, state_codec
from mavfleet.logs.foxglove_codec import encode_location, encode_pose, timestamp
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.logs.live_view import LiveView, LiveViewStats
from mavfleet.logs.mcap_chunks import CHUNK_SIZE, ChunkBuilder, FinishedChunk, McapFile
from mavfleet.logs.rotations import quat_from_euler
from mavfleet.logs.state_codec import encode_fields, encode_state, pose_fields

FLUSH_PERIOD_NS = 1_000_000_000
# pose and location at 50 Hz, at multiples of the period of the vehicle's time (those the figures sample the truth
# at: logs.analysis); the full state goes at the control rate
POSE_PERIOD_US = 20_000
TRANSFORM_PERIOD_US = 1_000_000
SHARED_TOPICS = {schemas.TRANSFORMS_TOPIC: "foxglove.FrameTransform"}  # topics of all vehicles, one channel each
VERSIONED = ("mavfleet", "jsbsim", "pymavlink", "casadi", "mcap", "numpy")


def run_metadata(command: str, extra: dict[str, object] | None = None) -> dict[str, str]:
    """What a log says of the run that wrote it: the command, its arguments, versions, wall-clock start."""
    meta = {
        "command": command,
        "argv": json.dumps(sys.argv),
        "wall_clock_start_ns": str(time.time_ns()),
        "wall_clock_start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python": platform.python_version(),
    }
    for name in VERSIONED:
        with contextlib.suppress(package_metadata.PackageNotFoundError):
            meta[f"version_{name}"] = package_metadata.version(name)
    meta.update({k: str(v) for k, v in (extra or {}).items() if v is not None})
    return meta


class LogExistsError(ValueError):
    """Writing the log would destroy a file that exists; `path` names it."""

    def __init__(self, path: Path) -> None:
        self.path = path
        super().__init__(self.advice("let it be overwritten"))

    def advice(self, overwrite: str) -> str:
        """What to do, `overwrite` naming how to allow overwriting (a command line's option)."""
        return f"{self.path}: the file exists (another run's log?); give a new name, or {overwrite}"


def check_new_log(path: Path, overwrite: bool) -> None:
    """A ValueError naming the file if it is no file or a symbolic link (dangling or not: a log goes where it is
    named, not where a link leads), a LogExistsError if writing it would destroy one."""
    if path.is_symlink():
        raise ValueError(f"{path}: is a symbolic link (to {os.readlink(path)}): give the log's own path")
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a file")
    if path.exists() and not overwrite:
        raise LogExistsError(path)


# protobuf schemas by name: (encoding, FileDescriptorSet); the rest are logs.schemas' JSON schemas
PROTOBUF_SCHEMAS = {
    state_codec.SCHEMA_NAME: state_codec.SCHEMA_DATA,
    foxglove_codec.LOCATION_FIX: foxglove_codec.SCHEMA_DATA[foxglove_codec.LOCATION_FIX],
    foxglove_codec.POSE_IN_FRAME: foxglove_codec.SCHEMA_DATA[foxglove_codec.POSE_IN_FRAME],
}
SCHEMA_IDS: dict[str, int] = {
    name: i for i, name in enumerate((*(t for t in schemas.SCHEMAS if t not in PROTOBUF_SCHEMAS), *PROTOBUF_SCHEMAS), 1)
}  # the same in every process writing chunks for one file
_SCHEMA_NAMES = {i: name for name, i in SCHEMA_IDS.items()}


def schema_definition(schema_id: int) -> tuple[str, str, bytes] | None:
    """A schema id's (name, encoding, data) as the file holds it: protobuf's FileDescriptorSet or a JSON schema;
    None for 0 (a channel without a schema)."""
    name = _SCHEMA_NAMES.get(schema_id)
    if name is None:
        return None
    if name in PROTOBUF_SCHEMAS:
        return name, "protobuf", PROTOBUF_SCHEMAS[name]
    return name, "jsonschema", schemas.schema_bytes(name)


CHANNEL_ID_MAX = 65535  # MCAP channel ids are uint16

# What a simulated vehicle, its world and a run hand the recorder as tuples (McapRecorder.write): the kind, then
# the arguments of the method that kind names, but for "state", whose last element is logs.state_codec.encode_fields'
# arguments (all immutable, so a record can wait to be encoded: a batch written after the tick, or another process).
RECORD_KINDS = {
    "state": "(t_us, sysid, fields): the control-rate truth, rotors and setpoints",
    "frame": "(t_us, sysid, link, direction, bytes): a MAVLink datagram in or out of a link",
    "event": "(t_us, sysid, severity, text)",
    "scene": "(t_us, foxglove.SceneUpdate dict, topic): the formation's slots and path, the world's actors",
    "formation": "(t_us, sysid, tick dict): a formation agent's tick",
    "raw": "(t_us, topic, encoding, bytes): a simulator port's traffic that is not MAVLink",
}


@dataclass(slots=True)
class _VehicleChannels:
    """A vehicle's state, location and pose channels, and when its next pose and transform are due (us)."""

    state: int
    location: int
    pose: int
    frame_id: bytes  # the location's frame
    home_frame: bytes  # the pose's frame
    next_pose_us: int = 0
    next_transform_us: int = 0


def channel_block(index: int, writers: int) -> range:
    """The channel ids of recorder `index` of a file written by `writers` worker recorders and the file's own
    (index 0): disjoint blocks of the uint16 ids, so chunks built in different processes never clash."""
    size = CHANNEL_ID_MAX // (writers + 1)
    return range(1 + index * size, 1 + (index + 1) * size)


@dataclass(slots=True)
class WorkerChunk:
    """What a recorder without a file (a fleet worker's) hands the one with the file: a finished chunk,
    and the messages on topics every worker shares (the transforms), for the file's own channel."""

    chunk: FinishedChunk | None
    shared: list[tuple[str, int, bytes]]  # topic, log time (us), JSON data

    @property
    def end_us(self) -> int:
        times = [t for _, t, _ in self.shared] + ([self.chunk.end_ns // 1000] if self.chunk else [])
        return max(times, default=0)


class McapRecorder:
    def __init__(
        self,
        path: str | Path | None,
        metadata: dict[str, str] | None = None,
        frame_origin: GeodeticPoint | None = None,
        overwrite: bool = False,
        send: Callable[[WorkerChunk], None] | None = None,
        channel_ids: range = range(1, CHANNEL_ID_MAX + 1),
        live: LiveView | None = None,
        flush_period_ns: int = FLUSH_PERIOD_NS,
    ) -> None:
        """`frame_origin`: the shared frame's origin (lat, lon deg, alt m AMSL); without it no transforms.

        A file that exists is never truncated unless `overwrite` (the CLI's --force): it may be
        another fleet's log. With `path` None the recorder has no file: it hands every finished chunk
        to `send` (a fleet worker's, to the recording process's `add_chunk`), numbering its channels
        from `channel_ids`, a range no other recorder of the file uses.

        With `live` (logs.live_view) every message, its own and those of the chunks added, is also served to the
        live view's viewers; the recorder closes it. A recorder with `live` alone writes no file (`--foxglove`
        without `--record`). A chunk is finished at least every `flush_period_ns` of log time.
        """
        if path is not None and send is not None:
            raise ValueError("a recorder writes a file (path) or hands its chunks on (send), not both")
        if path is None and send is None and live is None:
            raise ValueError("a recorder writes a file (path), hands its chunks on (send) or serves a live view")
        self._chunks = ChunkBuilder()
        self._send = send
        self._live = live
        self.live_stats: LiveViewStats | None = None  # the live view's, once closed
        self._chunked = path is not None or send is not None  # a live view alone builds no chunks
        self._flush_period_ns = flush_period_ns
        self._file: McapFile | None = None
        if path is not None:
            self.path = Path(path)
            check_new_log(self.path, overwrite)
            try:
                self._stream = self.path.open("wb")
            except OSError as exc:
                raise OSError(exc.errno, f"cannot write the log {self.path}: {exc.strerror}") from None
            try:
                self._file = McapFile(self._stream, library="mavfleet")
                for sid in SCHEMA_IDS.values():
                    name, encoding, data = schema_definition(sid)
                    self._file.add_schema(Schema(id=sid, name=name, encoding=encoding, data=data))
            except OSError:
                with contextlib.suppress(OSError):  # what could not be written cannot be flushed either
                    self._stream.close()
                raise
        self._channel_ids = iter(channel_ids)
        self._channels: dict[str, int] = {}
        self._vehicles: dict[int, _VehicleChannels] = {}
        self._frame_channels: dict[tuple[int, str, str], int] = {}
        self._seq: dict[int, int] = {}
        self._shared_out: list[tuple[str, int, bytes]] = []
        self._last_flush_ns = 0
        self._homes: dict[int, tuple[float, float, float]] = {}  # shared-frame NED of each vehicle's home (m)
        self._shared = LocalTangentPlane(frame_origin) if frame_origin is not None else None
        meta = {k: str(v) for k, v in (metadata or {}).items()}
        if frame_origin is not None:
            meta["frame_origin"] = ",".join(repr(x) for x in frame_origin.astuple())
        if meta and self._file is not None:
            self._file.add_metadata("mavfleet", meta)

    def _channel(self, topic: str, encoding: str, schema: str | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = next(self._channel_ids, None)
            if cid is None:
                raise ValueError(f"the log has no channel id left for {topic}")
            self._channels[topic] = cid
            sid = SCHEMA_IDS[schema] if schema else 0
            if self._chunked:
                self._chunks.add_channel(Channel(id=cid, schema_id=sid, topic=topic, message_encoding=encoding,
                                                 metadata={}))  # fmt: skip
            if self._live is not None:
                self._live.advertise(cid, topic, encoding, schema_definition(sid))
        return cid

    def _write(self, channel: int, time_us: int, data: bytes) -> None:
        t_ns = time_us * 1000
        if self._live is not None:
            self._live.publish(channel, t_ns, data)
        if not self._chunked:
            return
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        size = self._chunks.add_message(channel, t_ns, data, seq)
        if t_ns - self._last_flush_ns >= self._flush_period_ns:
            self._last_flush_ns = t_ns
            self.flush()
        elif size > CHUNK_SIZE:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if not self._chunked:
            return
        chunk = self._chunks.finish()
        if self._file is not None:
            if chunk is not None:
                self._file.add_chunk(chunk)
        elif chunk is not None or self._shared_out:
            self._send(WorkerChunk(chunk, self._shared_out))
            self._shared_out = []

    def flush(self) -> None:
        """Finish the chunk in progress and hand it on (to the file, flushed to the disk, or to `send`)."""
        self._finish_chunk()
        if self._file is not None:
            self._file.flush()

    def add_chunk(self, item: WorkerChunk) -> None:
        """A worker recorder's chunk, and its messages on shared topics, into this recorder's file and live view."""
        if self._send is not None:
            raise ValueError("add_chunk needs the recorder that writes the file or serves the live view")
        if item.chunk is not None:
            if self._file is not None:
                self._file.add_chunk(item.chunk)
                self._file.flush()  # a worker's chunk holds up to a second of its log: on the disk at once
            if self._live is not None:
                self._live.publish_chunk(item.chunk, schema_definition)
        for topic, time_us, data in item.shared:
            self._write(self._channel(topic, "json", SHARED_TOPICS[topic]), time_us, data)

    # -- what is recorded ---------------------------------------------------------------------
    def write(self, record: tuple) -> None:
        """One record (RECORD_KINDS)."""
        kind = record[0]
        if kind == "state":  # every vehicle, every control tick: first
            self.state(record[1], record[2], encode_fields(*record[3]))
        elif kind == "frame":
            self.frame(record[1], record[2], record[3], record[4], record[5])
        elif kind == "event":
            self.event(record[1], record[2], record[3], record[4])
        elif kind == "scene":
            self.scene(record[1], record[2], record[3])
        elif kind == "formation":
            self.formation(record[1], record[2], record[3])
        elif kind == "raw":
            self.raw(record[2], record[3], record[1], record[4])
        else:
            raise ValueError(f"no record kind {kind!r} (RECORD_KINDS)")

    def raw(self, topic: str, encoding: str, time_us: int, data: bytes) -> None:
        """A message of any encoding on a topic of its own, without a schema (tools and benchmarks)."""
        self._write(self._channel(topic, encoding, None), time_us, data)

    def frame(self, time_us: int, sysid: int, link: str, direction: str, data: bytes) -> None:
        """One raw MAVLink datagram (or TCP chunk) in or out of a vehicle's link."""
        key = (sysid, link, direction)
        cid = self._frame_channels.get(key)
        if cid is None:
            topic = schemas.frame_topic(sysid, link, direction)
            cid = self._frame_channels[key] = self._channel(topic, schemas.FRAME_ENCODING, None)
        self._write(cid, time_us, data)

    def state(self, time_us: int, sysid: int, state: bytes | dict) -> None:
        """Ground truth and rotor commands (logs.state_codec: protobuf bytes, or the dict); also pose and
        location at 50 Hz."""
        data = state if isinstance(state, bytes) else encode_state(state)
        v = self._vehicles.get(sysid) or self._add_vehicle(sysid)
        self._write(v.state, time_us, data)
        pose_due = time_us >= v.next_pose_us
        transform_due = time_us >= v.next_transform_us and self._shared is not None
        if not (transform_due or pose_due):
            return
        position, euler, lat, lon, alt = pose_fields(data)
        if transform_due:
            v.next_transform_us = time_us + TRANSFORM_PERIOD_US
            self._transform(time_us, sysid, position, lat, lon, alt)
        if not pose_due:
            return
        v.next_pose_us = (time_us // POSE_PERIOD_US + 1) * POSE_PERIOD_US
        stamp = timestamp(time_us)
        self._write(v.location, time_us, encode_location(stamp, v.frame_id, lat, lon, alt))
        w, x, y, z = quat_from_euler(*euler)
        self._write(v.pose, time_us, encode_pose(stamp, v.home_frame, position, (x, y, z, w)))

    def _add_vehicle(self, sysid: int) -> _VehicleChannels:
        v = self._vehicles[sysid] = _VehicleChannels(
            self._channel(schemas.state_topic(sysid), state_codec.ENCODING, state_codec.SCHEMA_NAME),
            self._channel(schemas.location_topic(sysid), foxglove_codec.ENCODING, foxglove_codec.LOCATION_FIX),
            self._channel(schemas.pose_topic(sysid), foxglove_codec.ENCODING, foxglove_codec.POSE_IN_FRAME),
            f"vehicle{sysid}".encode(),
            schemas.home_frame(sysid).encode(),
        )
        return v

    def _transform(self, time_us: int, sysid: int, position, lat: float, lon: float, alt: float) -> None:
        """The shared frame to this vehicle's home frame: where its home lies in the shared frame."""
        home = self._homes.get(sysid)
        if home is None:  # where it is in the shared frame, less where it is from its home
            here = self._shared.to_ned(lat, lon, alt)
            home = self._homes[sysid] = tuple(a - b for a, b in zip(here, position, strict=True))
        transform = {
            "timestamp": schemas.stamp(time_us),
            "parent_frame_id": schemas.SHARED_FRAME,
            "child_frame_id": schemas.home_frame(sysid),
            "translation": dict(zip("xyz", home, strict=True)),
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        }
        data = json.dumps(transform).encode()
        if self._send is not None:  # a topic every worker writes: the file's recorder gives it one channel
            self._shared_out.append((schemas.TRANSFORMS_TOPIC, time_us, data))
        else:
            self._write(self._channel(schemas.TRANSFORMS_TOPIC, "json", SHARED_TOPICS[schemas.TRANSFORMS_TOPIC]),
                        time_us, data)  # fmt: skip

    def scene(self, time_us: int, update: dict, topic: str = schemas.SCENE_TOPIC) -> None:
        """A foxglove.SceneUpdate in the shared frame (the reference path and the slots; on WORLD_SCENE_TOPIC
        the world's actors)."""
        cid = self._channel(topic, "json", "foxglove.SceneUpdate")
        self._write(cid, time_us, json.dumps(update, allow_nan=False, default=_finite).encode())

    def event(self, time_us: int, sysid: int, severity: int, text: str) -> None:
        """An event (arming, mode change, failsafe, refusal) with its MAVLink severity."""
        log = {
            "timestamp": schemas.stamp(time_us),
            "level": schemas.LOG_LEVEL.get(severity, 2),
            "message": text,
            "name": f"vehicle{sysid}",
            "file": "",
            "line": 0,
        }
        cid = self._channel(schemas.events_topic(sysid), "json", "foxglove.Log")
        self._write(cid, time_us, json.dumps(log).encode())

    def formation(self, time_us: int, sysid: int, tick: dict) -> None:
        """One formation agent tick (schemas.FORMATION_TICK)."""
        cid = self._channel(schemas.formation_topic(sysid), "json", "mavfleet.FormationTick")
        self._write(cid, time_us, json.dumps(tick, allow_nan=False, default=_finite).encode())

    def close(self) -> None:
        """Finish the file (its last chunk and the summary), or hand a worker's last chunk on; stop the live view."""
        try:
            self._finish_chunk()
            if self._file is not None:
                self._file.finish()
                self._stream.close()
        finally:
            self._close_live()

    def abandon(self) -> None:
        """Stop after a write error: close the file as it is (readable up to its last whole chunk); the live view
        goes on."""
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._stream.close()
        self._file = None
        self._chunked = False

    def _close_live(self) -> None:
        if self._live is not None:
            self._live.close()
            self.live_stats = self._live.stats
            self._live = None

    @property
    def live(self) -> LiveView | None:
        return self._live


def _finite(value):
    raise TypeError(f"not JSON serialisable: {value!r}")
