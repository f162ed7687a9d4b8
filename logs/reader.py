"""Reading mavfleet MCAP files, including ones cut short by a crash."""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    log_time_ns: int
    data: bytes
    encoding: str

    def json(self) -> dict:
        return json.loads(self.data)


def read_messages(path: str | Path) -> Iterator[RecordedMessage]:
    """Every message in file order. A file that ends mid-record (a killed writer) yields what is whole."""
    channels: dict[int, Channel] = {}
    with Path(path).open("rb") as f:
        reader = StreamReader(f, skip_magic=False)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, OSError):
                return  # truncated: everything before it has been read
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                ch = channels[record.channel_id]
                yield RecordedMessage(ch.topic, record.log_time, record.data, ch.message_encoding)


def read_recorded(path: str | Path, topic_prefix: str = "") -> list[RecordedMessage]:
    return [m for m in read_messages(path) if m.topic.startswith(topic_prefix)]
