"""Reading mavfleet MCAP files, including ones cut short by a crash or with a damaged chunk.

    log = LogReader("fleet.mcap")
    for m in log.messages():          # file order; topic, log_time_ns, data, encoding
        ...
    log.report.complete, log.report.losses, log.metadata

The reader walks the records itself (the MCAP spec, "Records"), so damage costs only what it
touched: a record cut off at the end of the file yields every whole record before the cut, even
inside a zstd chunk (zstd decompresses a truncated frame up to where it stops); a chunk whose
CRC does not match is skipped and the reader goes on with the next record. `report` says what
was lost (log-time range and bytes), once. (mcap's own StreamReader raises at the first damaged
byte.)
"""

from __future__ import annotations

import io
import json
import mmap
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, Schema

from mavfleet.logs import foxglove_codec, state_codec
from mavfleet.logs.state_codec import decode_state

MAGIC = b"\x89MCAP0\r\n"
_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time; then the data


class LogFileError(ValueError):
    """The log cannot be opened: missing, unreadable, or a folder."""


class NotMcapError(ValueError):
    """The file is not an MCAP file (its first bytes are not the magic)."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    log_time_ns: int
    data: bytes
    encoding: str
    schema: str = ""  # the channel's schema name

    def json(self) -> dict:
        return json.loads(self.data)

    def decode(self) -> dict:
        """The message as a dict: JSON as it is; protobuf as the JSON records were (the vehicle state as
        logs.state_codec spells it, foxglove.LocationFix and PoseInFrame as logs.foxglove_codec does)."""
        if self.encoding == state_codec.ENCODING:
            if self.schema in foxglove_codec.SCHEMA_DATA:
                return foxglove_codec.decode(self.schema, self.data)
            return decode_state(self.data)
        return json.loads(self.data)


@dataclass(frozen=True, slots=True)
class Loss:
    """A part of the file that could not be read: byte offset and length, and the log times it held."""

    offset: int
    bytes: int
    reason: str
    start_ns: int | None = None  # log-time range of the lost messages, where the chunk header says
    end_ns: int | None = None

    def describe(self) -> str:
        when = ""
        if self.start_ns is not None and self.end_ns is not None:
            when = f", log time {self.start_ns * 1e-9:.3f}-{self.end_ns * 1e-9:.3f} s"
        return f"{self.bytes} bytes at offset {self.offset}{when}: {self.reason}"


@dataclass
class ReadReport:
    """What a read found: whether the file is whole, and what it lost."""

    path: Path
    size_bytes: int = 0
    complete: bool = False  # the footer and closing magic were read: summary and indexes present
    last_time_ns: int | None = None  # the latest log time of a message that was read
    messages: int = 0
    losses: list[Loss] = field(default_factory=list)

    @property
    def lost_bytes(self) -> int:
        return sum(loss.bytes for loss in self.losses)

    def warning(self) -> str | None:
        """One paragraph for the user, or None for a whole, undamaged file."""
        if self.complete and not self.losses:
            return None
        upto = f"{self.last_time_ns * 1e-9:.3f} s" if self.last_time_ns is not None else "nothing"
        head = f"{self.path}: " + ("damaged" if self.complete else "cut off (no summary)")
        lines = [f"{head}; readable up to log time {upto}, {self.messages} messages"]
        lines += [f"  lost {loss.describe()}" for loss in self.losses]
        return "\n".join(lines)


class LogReader:
    """One pass over a file's records; `messages()` may be called again for another pass."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._size = self.path.stat().st_size
            with self.path.open("rb") as f:
                magic = f.read(len(MAGIC))
        except OSError as exc:
            raise LogFileError(f"{self.path}: cannot read it: {exc.strerror}") from None
        if magic != MAGIC:
            raise NotMcapError(f"{self.path}: not an MCAP file (it does not start with the MCAP magic)")
        self.metadata: dict[str, dict[str, str]] = {}
        self.channels: dict[int, Channel] = {}
        self.schemas: dict[int, Schema] = {}
        self.report = ReadReport(self.path, self._size)
        self._topics: Callable[[str], bool] | None = None
        self._wanted: dict[int, bool] = {}

    def read_metadata(self) -> dict[str, dict[str, str]]:
        """The file's metadata records (name -> key/values), without opening its chunks."""
        with self.path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            offset = len(MAGIC)
            while offset + _HEAD.size <= len(data):
                opcode, length = _HEAD.unpack_from(data, offset)
                end = offset + _HEAD.size + length
                if end > len(data) or opcode == Opcode.FOOTER:
                    break
                if opcode == Opcode.METADATA:
                    self._record(opcode, data[offset + _HEAD.size : end], offset)
                offset = end
        return self.metadata

    def messages(self, topics: Callable[[str], bool] | None = None) -> Iterator[RecordedMessage]:
        """Every readable message in file order, or those whose topic `topics` accepts.

        Fills `report`, `metadata`, `channels` and `schemas` as it goes.
        """
        for record in self.records(topics):
            if isinstance(record, Message):
                ch = self.channels[record.channel_id]
                schema = self.schemas.get(ch.schema_id)
                yield RecordedMessage(ch.topic, record.log_time, record.data, ch.message_encoding,
                                      schema.name if schema else "")  # fmt: skip

    def records(self, topics: Callable[[str], bool] | None = None) -> Iterator[object]:
        """Every readable record, chunks opened; Schema, Channel and Metadata are also kept on self.

        With `topics`, messages on other channels are counted but not yielded.
        """
        self.report = ReadReport(self.path, self._size)
        self._topics = topics
        self._wanted: dict[int, bool] = {}
        with self.path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            yield from self._walk(data)

    def _walk(self, data) -> Iterator[object]:  # data: the file, mapped
        offset = len(MAGIC)
        while offset < len(data):
            if offset + _HEAD.size > len(data):
                self._lose(offset, len(data) - offset, "a record cut off in its header")
                return
            opcode, length = _HEAD.unpack_from(data, offset)
            body_at = offset + _HEAD.size
            end = body_at + length
            if opcode == Opcode.CHUNK:
                yield from self._chunk(data, offset, body_at, end)
            elif end > len(data):
                self._lose(offset, len(data) - offset, f"a record (opcode {opcode:#04x}) cut off")
                return
            elif opcode == Opcode.FOOTER:
                self.report.complete = data[end : end + len(MAGIC)] == MAGIC
                return
            else:
                record = self._record(opcode, data[body_at:end], offset)
                if record is not None:
                    yield record
            if end > len(data):
                return
            offset = end

    # -- records --------------------------------------------------------------------------------
    def _record(self, opcode: int, body: bytes, offset: int) -> object | None:
        try:
            if opcode == Opcode.MESSAGE:
                channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(body, 0)
                r = self.report
                r.messages += 1
                if r.last_time_ns is None or log_time > r.last_time_ns:
                    r.last_time_ns = log_time
                if not self._wanted.get(channel_id, False):
                    return None
                return Message(channel_id, log_time, body[_MESSAGE.size :], publish_time, sequence)
            if opcode == Opcode.CHANNEL:
                record = Channel.read(ReadDataStream(io.BytesIO(body)))
                self.channels[record.id] = record
                self._wanted[record.id] = self._topics is None or self._topics(record.topic)
                return record
            if opcode == Opcode.SCHEMA:
                record = Schema.read(ReadDataStream(io.BytesIO(body)))
                self.schemas[record.id] = record
                return record
            if opcode == Opcode.METADATA:
                record = Metadata.read(ReadDataStream(io.BytesIO(body)))
                self.metadata[record.name] = dict(record.metadata)
                return record
        except (struct.error, ValueError, UnicodeDecodeError, EOFError) as exc:
            self._lose(offset, len(body) + _HEAD.size, f"an unreadable record (opcode {opcode:#04x}): {exc}")
        return None  # indexes, statistics and the rest of the summary: rebuilt by whoever needs them

    def _chunk(self, data: bytes, offset: int, body_at: int, end: int) -> Iterator[object]:
        available = data[body_at : min(end, len(data))]
        cut = end > len(data)
        try:
            start_ns, end_ns, size, crc = struct.unpack_from("<QQQI", available, 0)
            (n,) = struct.unpack_from("<I", available, 28)
            compression = available[32 : 32 + n].decode()
            (records_len,) = struct.unpack_from("<Q", available, 32 + n)
        except (struct.error, UnicodeDecodeError):
            self._lose(offset, len(data) - offset if cut else end - offset, "a chunk cut off in its header")
            return
        payload = available[40 + n : 40 + n + records_len]
        try:
            inner = _decompress(compression, payload, size, partial=cut)
        except Exception as exc:  # noqa: BLE001 - zstd and lz4 raise their own error types
            self._lose(offset, len(available) + _HEAD.size, f"a chunk that does not decompress: {exc}",
                       start_ns, end_ns)  # fmt: skip
            return
        if not cut and crc and zlib.crc32(inner) != crc:
            self._lose(offset, end - offset, "a chunk whose CRC does not match its data", start_ns, end_ns)
            return
        last_ns = self.report.last_time_ns
        pos = 0
        while pos + _HEAD.size <= len(inner):
            opcode, length = _HEAD.unpack_from(inner, pos)
            if pos + _HEAD.size + length > len(inner):
                break
            record = self._record(opcode, inner[pos + _HEAD.size : pos + _HEAD.size + length], offset)
            if record is not None:
                yield record
            pos += _HEAD.size + length
        if cut or pos < len(inner):
            whole = self.report.last_time_ns if self.report.last_time_ns != last_ns else start_ns
            self._lose(offset, len(data) - offset if cut else end - offset,
                       "the file ends inside this chunk" if cut else "a chunk with a damaged record",
                       whole, end_ns)  # fmt: skip

    def _lose(self, offset: int, nbytes: int, reason: str, start_ns: int | None = None, end_ns=None) -> None:
        self.report.losses.append(Loss(offset, max(nbytes, 0), reason, start_ns, end_ns))


def _decompress(compression: str, payload: bytes, size: int, partial: bool) -> bytes:
    if compression == "":
        return payload
    if compression == "zstd":
        import zstandard

        if partial:  # a streaming decompressor gives what the bytes so far hold
            return zstandard.ZstdDecompressor().decompressobj().decompress(payload)
        return zstandard.ZstdDecompressor().decompress(payload, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(payload)
    raise ValueError(f"unknown chunk compression {compression!r}")


def read_messages(
    path: str | Path, report: list[ReadReport] | None = None, topics: Callable[[str], bool] | None = None
) -> Iterator[RecordedMessage]:
    """Every readable message in file order (or those `topics` accepts); a damaged or cut file yields
    what is whole. Pass a list as `report` to receive the ReadReport once the messages are exhausted.
    """
    log = LogReader(path)
    yield from log.messages(topics)
    if report is not None:
        report.append(log.report)


def read_recorded(path: str | Path, topic_prefix: str = "") -> list[RecordedMessage]:
    return [m for m in read_messages(path) if m.topic.startswith(topic_prefix)]
