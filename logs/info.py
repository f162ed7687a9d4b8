"""What a log holds: vehicles, duration, channels with counts and rates, metadata, and whether it is whole.

    summary = summarize("fleet.mcap")
    print(format_summary(summary))

Like `mcap info`, but read record by record (logs.reader), so a cut or damaged file is summarised
up to its last good record, and says what it lost.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Message

from mavfleet.logs.reader import LogReader, ReadReport

VEHICLE_TOPIC = re.compile(r"^/(?:formation/)?vehicle(\d+)(?:/|$)")
LONG_METADATA = {"scenario_toml", "argv"}  # shown by length; `logs info --metadata` prints them whole


@dataclass
class ChannelSummary:
    topic: str
    encoding: str
    schema: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float:
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns == self.first_ns:
            return 0.0
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class LogSummary:
    path: Path
    report: ReadReport
    channels: list[ChannelSummary]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def vehicles(self) -> list[int]:
        ids = {int(m.group(1)) for c in self.channels if (m := VEHICLE_TOPIC.match(c.topic))}
        return sorted(ids)

    @property
    def start_ns(self) -> int | None:
        firsts = [c.first_ns for c in self.channels if c.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [c.last_ns for c in self.channels if c.last_ns is not None]
        return max(lasts) if lasts else None

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    def as_dict(self) -> dict:
        r = self.report
        return {
            "path": str(self.path),
            "bytes": r.size_bytes,
            "complete": r.complete,
            "readable_up_to_s": None if r.last_time_ns is None else r.last_time_ns * 1e-9,
            "losses": [loss.describe() for loss in r.losses],
            "vehicles": self.vehicles,
            "start_s": None if self.start_ns is None else self.start_ns * 1e-9,
            "duration_s": self.duration_s,
            "messages": r.messages,
            "channels": [
                {"topic": c.topic, "encoding": c.encoding, "schema": c.schema, "count": c.count, "rate_hz": c.rate_hz}
                for c in self.channels
            ],
            "metadata": self.metadata,
        }


def summarize(path: str | Path) -> LogSummary:
    """Read the whole file once and count what it holds."""
    log = LogReader(path)
    by_id: dict[int, ChannelSummary] = {}
    for record in log.records():
        if not isinstance(record, Message):
            continue
        channel_id = record.channel_id
        c = by_id.get(channel_id)
        if c is None:
            ch = log.channels[channel_id]
            schema = log.schemas.get(ch.schema_id)
            c = by_id[channel_id] = ChannelSummary(ch.topic, ch.message_encoding, schema.name if schema else "")
        c.count += 1
        t = record.log_time
        c.first_ns = t if c.first_ns is None or t < c.first_ns else c.first_ns
        c.last_ns = t if c.last_ns is None or t > c.last_ns else c.last_ns
    channels = sorted(by_id.values(), key=lambda c: c.topic)
    return LogSummary(Path(path), log.report, channels, dict(log.metadata))


def format_summary(s: LogSummary, full_metadata: bool = False) -> str:
    r = s.report
    state = "complete (summary and indexes present)" if r.complete and not r.losses else (
        "damaged" if r.complete else "cut off: no summary (the writer did not finish)")  # fmt: skip
    upto = "nothing" if r.last_time_ns is None else f"{r.last_time_ns * 1e-9:.3f} s"
    lines = [
        f"file:      {s.path} ({r.size_bytes:,} bytes)",
        f"state:     {state}; readable up to log time {upto}",
    ]
    lines += [f"lost:      {loss.describe()}" for loss in r.losses]
    start = "-" if s.start_ns is None else f"{s.start_ns * 1e-9:.3f} s"
    lines += [
        f"vehicles:  {', '.join(str(v) for v in s.vehicles) or 'none'}",
        f"log time:  from {start} (simulation time since boot), {s.duration_s:.3f} s",
        f"messages:  {r.messages:,}",
        "channels:",
    ]
    width = max((len(c.topic) for c in s.channels), default=10)
    for c in s.channels:
        kind = c.schema or c.encoding
        lines.append(f"  {c.topic:<{width}}  {c.count:>8,} msgs  {c.rate_hz:8.1f} Hz  {kind}")
    for name, meta in s.metadata.items():
        lines.append(f"metadata {name}:")
        for k, v in meta.items():
            shown = v if full_metadata or k not in LONG_METADATA else f"({len(v)} characters; --metadata shows it)"
            lines.append(f"  {k}: {shown}")
    return "\n".join(lines)
