"""MCAP written fast: chunks built with one struct.pack per message, and the file they are appended to.

    chunks = ChunkBuilder()
    chunks.add_channel(Channel(id=1, schema_id=0, topic="/a", message_encoding="json", metadata={}))
    chunks.add_message(1, log_time_ns, data, sequence)
    out = McapFile(open("a.mcap", "wb"))
    out.add_chunk(chunks.finish())    # any number of builders, in any process, may feed one file
    out.finish()

mcap's Writer spends 3.3 us of Python on each message (a Message object, a record builder's eight
writes, an index entry); a fleet records about two messages per vehicle per control tick, so that was
most of what recording cost. Here a message is one struct.pack into the chunk and one index entry.
A finished chunk is plain bytes and a few numbers, so a fleet worker builds and compresses its own
chunks and the recording process only appends them (`McapFile.add_chunk`) and keeps the summary.

The records are the MCAP spec's ("Records": Message, Chunk, Message Index; the summary section's
Chunk Index, Statistics and Summary Offset records as mcap's own Writer writes them, with mcap's
record classes for everything outside the hot path). Chunks are zstd-compressed at level -1 (zstd's
first "fast" level; any zstd reader takes it) and carry the CRC of their records; message indexes give
offsets within the uncompressed records, so a chunk can be built before anyone knows where in the file
it will land. Level -1 compresses a flying fleet's records fastest for a file barely larger than
level 1's, and decompresses faster too (`python -m mavfleet.tools.bench.recording` measures recording).

A chunk holds up to 4 MiB (mcap's Python Writer defaults to 1 MiB); it is finished sooner at every
second of log time (recorder.FLUSH_PERIOD_NS), so a crash loses no more than that. Large chunks keep
recording cheap: what a chunk costs is mostly its hand-over to the recording process, once a chunk.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
CHUNK_SIZE = 4 * 1024 * 1024  # uncompressed bytes at which a chunk is finished; see the docstring
COMPRESSION_LEVEL = -1  # zstd's; see the module's docstring
_MESSAGE = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_OPCODE_MESSAGE = int(Opcode.MESSAGE)  # read for every message: an IntEnum member takes 70 ns to read, a global 15
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, uncompressed size, uncompressed CRC
_RECORD_HEAD = struct.Struct("<BQ")  # any record's opcode and length


@dataclass(slots=True)
class FinishedChunk:
    """A chunk ready to append to a file: its Chunk record and what the file's summary needs of it."""

    record: bytes  # the whole Chunk record (opcode, length, fields, compressed records)
    message_indexes: list[tuple[int, bytes]]  # per channel in the chunk: (channel id, its Message Index record)
    start_ns: int  # the earliest and latest log time of its messages
    end_ns: int
    uncompressed_size: int
    compressed_size: int
    counts: dict[int, int]  # messages per channel id
    channels: list[Channel] = field(default_factory=list)  # the channels first defined in this chunk


class ChunkBuilder:
    """The records of one chunk being filled: channel definitions and messages, with their index."""

    def __init__(self, compression_level: int = COMPRESSION_LEVEL) -> None:
        self._records = bytearray()
        self._index: dict[int, list[int]] = {}  # channel id -> log time, offset, log time, offset, ...
        self._channels: list[Channel] = []
        self._compressor = zstandard.ZstdCompressor(level=compression_level)

    def add_channel(self, channel: Channel) -> None:
        """Define a channel in this chunk (before its first message, as readers of the data section need)."""
        builder = RecordBuilder()
        channel.write(builder)
        self._records += builder.end()
        self._channels.append(channel)

    def add_message(self, channel_id: int, log_time_ns: int, data: bytes, sequence: int) -> int:
        """One message (log and publish time the same, ns) on a channel this chunk or an earlier one defined;
        returns the chunk's uncompressed size (bytes)."""
        records = self._records
        entries = self._index.get(channel_id)
        if entries is None:
            entries = self._index[channel_id] = []
        entries.append(log_time_ns)
        entries.append(len(records))
        records += _MESSAGE.pack(_OPCODE_MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time_ns,
                                 log_time_ns)  # fmt: skip
        records += data
        return len(records)

    def finish(self) -> FinishedChunk | None:
        """The chunk, compressed, and a fresh builder; None while it holds no message (channel definitions
        wait for the chunk of their first message, as mcap's Writer does)."""
        if not self._index:
            return None
        start_ns = min(min(entries[::2]) for entries in self._index.values())
        end_ns = max(max(entries[::2]) for entries in self._index.values())
        data = bytes(self._records)
        compressed = self._compressor.compress(data)
        compression = b"zstd"
        length = 8 + 8 + 8 + 4 + 4 + len(compression) + 8 + len(compressed)
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, length, start_ns, end_ns, len(data), zlib.crc32(data))
        record = b"".join((head, struct.pack("<I", len(compression)), compression,
                           struct.pack("<Q", len(compressed)), compressed))  # fmt: skip
        indexes = [(cid, _message_index(cid, entries)) for cid, entries in self._index.items()]
        counts = {cid: len(entries) // 2 for cid, entries in self._index.items()}
        chunk = FinishedChunk(record, indexes, start_ns, end_ns, len(data), len(compressed), counts, self._channels)
        self._records = bytearray()
        self._index = {}
        self._channels = []
        return chunk


def chunk_messages(chunk: FinishedChunk, decompressor: zstandard.ZstdDecompressor) -> Iterator[tuple[int, int, bytes]]:
    """(channel id, log time ns, data) of every message of a chunk ChunkBuilder finished, in its order: its records
    read back (for a live view of chunks built in other processes)."""
    record = chunk.record
    at = _CHUNK_HEAD.size  # then the compression's name, length-prefixed, and the records' length
    (name_length,) = struct.unpack_from("<I", record, at)
    records = decompressor.decompress(record[at + 4 + name_length + 8 :], max_output_size=chunk.uncompressed_size)
    view = memoryview(records)
    at, end = 0, len(records)
    while at < end:
        opcode, length = _RECORD_HEAD.unpack_from(records, at)
        if opcode == _OPCODE_MESSAGE:
            _, _, channel_id, _, log_time_ns, _ = _MESSAGE.unpack_from(records, at)
            yield channel_id, log_time_ns, bytes(view[at + _MESSAGE.size : at + _RECORD_HEAD.size + length])
        at += _RECORD_HEAD.size + length


def _message_index(channel_id: int, entries: list[int]) -> bytes:
    """A Message Index record: the channel's (log time, offset in the uncompressed records) pairs."""
    n = len(entries)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, channel_id, 8 * n, *entries)


class McapFile:
    """An MCAP file being written: header, schemas and metadata, then whole chunks, then the summary."""

    def __init__(self, stream: IO[bytes], library: str = "mavfleet", profile: str = "") -> None:
        self._stream = stream
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._start_ns: int | None = None
        self._end_ns = 0
        self._offset = 0
        self._write(MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def _write(self, data: bytes) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _write_record(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._write(builder.end())

    def add_schema(self, schema: Schema) -> None:
        """A schema, outside any chunk: before the chunks whose channels use it."""
        self._schemas[schema.id] = schema
        self._write_record(schema)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._offset
        self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._offset - offset, name=name))

    def add_chunk(self, chunk: FinishedChunk) -> None:
        """Append a finished chunk and its message indexes; its channels and counts go to the summary."""
        start = self._offset
        self._write(chunk.record)
        index_start = self._offset
        offsets = {}
        for cid, record in chunk.message_indexes:
            offsets[cid] = self._offset
            self._write(record)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.start_ns,
                message_end_time=chunk.end_ns,
                chunk_start_offset=start,
                chunk_length=index_start - start,
                message_index_offsets=offsets,
                message_index_length=self._offset - index_start,
                compression="zstd",
                compressed_size=chunk.compressed_size,
                uncompressed_size=chunk.uncompressed_size,
            )
        )
        for channel in chunk.channels:
            self._channels[channel.id] = channel
        for cid, n in chunk.counts.items():
            self._counts[cid] += n
        if chunk.counts:
            self._start_ns = chunk.start_ns if self._start_ns is None else min(self._start_ns, chunk.start_ns)
            self._end_ns = max(self._end_ns, chunk.end_ns)

    def flush(self) -> None:
        self._stream.flush()

    def finish(self) -> None:
        """Data End, the summary (schemas, channels, statistics, chunk and metadata indexes), the footer."""
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            begin = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=builder.count - begin))  # fmt: skip

        stats = Statistics(
            message_count=sum(self._counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=0,
            metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_ns or 0,
            message_end_time=self._end_ns,
            channel_message_counts=dict(self._counts),
        )
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start), crc)
        self._write(summary)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                  summary_crc=crc))  # fmt: skip
        self._write(MAGIC)
        self._stream.flush()
