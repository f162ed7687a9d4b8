"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) over a read-only set of files, as PX4's server answers it.

The protocol is the MAVLink spec's (mavlink.io/en/services/ftp.html); the answers follow PX4's
src/modules/mavlink/mavlink_ftp.cpp: one session (a second open is NoSessionsAvailable); a reply carries the
request's sequence number plus one, its opcode as req_opcode and ACK or NAK, a NAK its error code in data[0]
(and errno in data[1] for FailErrno); OpenFileRO answers the file's size (uint32); ReadFile and
BurstReadFile past the end are EOF; a burst streams the file from the offset asked, the last packet of each
35000 bytes marked burst_complete, and ends with EOF. A directory lists as PX4's: "F<name>\\t<size>\\0" and
"D<name>\\0" entries. The files are the vehicle's metadata (events_metadata.metadata_files); nothing can be
written, as on a read-only file system (FailErrno, EROFS).
"""

from __future__ import annotations

import errno
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.links import Link

HEADER = struct.Struct("<HBBBBBBI")  # seq_number, session, opcode, size, req_opcode, burst_complete, padding, offset
MAX_DATA = 251 - HEADER.size  # FILE_TRANSFER_PROTOCOL's payload is 251 bytes: 239 of data
BURST_CHUNK_BYTES = 35000  # PX4 marks a burst complete after this many bytes and waits to be asked again
BURST_PACKETS_PER_UPDATE = 50  # a burst's packets sent in one update (PX4 SITL: what 15000 bytes of tx buffer hold)


class Opcode(IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(IntEnum):
    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


WRITES = {Opcode.CREATE_FILE, Opcode.WRITE_FILE, Opcode.REMOVE_FILE, Opcode.CREATE_DIRECTORY,
          Opcode.REMOVE_DIRECTORY, Opcode.OPEN_FILE_WO, Opcode.TRUNCATE_FILE, Opcode.RENAME}  # fmt: skip


class Refusal(Exception):
    """A request the server answers with NAK: the error code, and errno for FAIL_ERRNO."""

    def __init__(self, code: FtpError, err: int = 0) -> None:
        super().__init__(code.name)
        self.code, self.err = code, err


@dataclass
class _Burst:
    """A burst in progress: to whom, from where, and the sequence number of its next packet."""

    link: Link
    target_system: int
    offset: int
    seq: int
    sent_bytes: int = 0


class FtpService:
    """Answers FILE_TRANSFER_PROTOCOL requests from `files` (path -> content), read-only."""

    def __init__(self, ctx: ServiceContext, files: dict[str, bytes]) -> None:
        self.ctx = ctx
        self.files = {_normal(path): data for path, data in files.items()}
        self._session: bytes | None = None  # the open file's content
        self._burst: _Burst | None = None

    def handlers(self) -> dict[str, Handler]:
        return {"FILE_TRANSFER_PROTOCOL": self._handle}

    @property
    def pending(self) -> bool:
        """A burst still has packets to send (update sends them)."""
        return self._burst is not None

    def _handle(self, link: Link, msg) -> None:
        payload = bytes(msg.payload).ljust(251, b"\0")
        seq, session, opcode, size, _, _, _, offset = HEADER.unpack_from(payload)
        data = payload[HEADER.size : HEADER.size + min(size, MAX_DATA)]
        try:
            if size > MAX_DATA:
                raise Refusal(FtpError.INVALID_DATA_SIZE)
            reply = self._work(opcode, session, offset, data, link, msg.get_srcSystem(), seq)
        except Refusal as refusal:
            body = bytes((refusal.code, refusal.err)) if refusal.code is FtpError.FAIL_ERRNO else bytes((refusal.code,))
            self._reply(link, msg.get_srcSystem(), seq + 1, Opcode.NAK, opcode, offset, body)
            return
        if reply is not None:
            self._reply(link, msg.get_srcSystem(), seq + 1, Opcode.ACK, opcode, offset, reply)

    def _work(self, opcode: int, session: int, offset: int, data: bytes, link: Link, sysid: int, seq: int):
        """The ACK's data for the request (None: the reply goes out otherwise, a burst); raises Refusal."""
        if opcode == Opcode.NONE:
            return b""
        if opcode == Opcode.TERMINATE_SESSION:
            if session != 0 or self._session is None:
                raise Refusal(FtpError.INVALID_SESSION)
            self._session = self._burst = None
            return b""
        if opcode == Opcode.RESET_SESSIONS:
            self._session = self._burst = None
            return b""
        if opcode == Opcode.LIST_DIRECTORY:
            return self._list(_path(data), offset)
        if opcode == Opcode.OPEN_FILE_RO:
            if self._session is not None:
                raise Refusal(FtpError.NO_SESSIONS_AVAILABLE)
            self._session = self._file(_path(data))
            return struct.pack("<I", len(self._session))
        if opcode == Opcode.READ_FILE:
            content = self._open(session)
            if offset >= len(content):
                raise Refusal(FtpError.EOF)
            return content[offset : offset + MAX_DATA]
        if opcode == Opcode.BURST_READ_FILE:
            self._open(session)
            self._burst = _Burst(link, sysid, offset, seq + 1)
            self.update()
            return None
        if opcode == Opcode.CALC_FILE_CRC32:
            return struct.pack("<I", zlib.crc32(self._file(_path(data))))
        if opcode in WRITES:
            raise Refusal(FtpError.FAIL_ERRNO, errno.EROFS)
        raise Refusal(FtpError.UNKNOWN_COMMAND)

    def update(self) -> None:
        """Send the next packets of a burst, as PX4's MavlinkFTP::send does from its stream."""
        burst = self._burst
        content = self._session
        for _ in range(BURST_PACKETS_PER_UPDATE):
            if burst is None or content is None:
                return
            seq, burst.seq = burst.seq, (burst.seq + 1) & 0xFFFF
            if burst.offset >= len(content):
                self._burst = None
                self._reply(burst.link, burst.target_system, seq, Opcode.NAK, Opcode.BURST_READ_FILE, burst.offset,
                            bytes((FtpError.EOF,)))  # fmt: skip
                return
            chunk = content[burst.offset : burst.offset + MAX_DATA]
            burst.sent_bytes += len(chunk)
            complete = burst.sent_bytes > BURST_CHUNK_BYTES
            self._reply(burst.link, burst.target_system, seq, Opcode.ACK, Opcode.BURST_READ_FILE, burst.offset,
                        chunk, burst_complete=complete)  # fmt: skip
            burst.offset += len(chunk)
            if complete:
                self._burst = None

    def _open(self, session: int) -> bytes:
        if session != 0 or self._session is None:
            raise Refusal(FtpError.INVALID_SESSION)
        return self._session

    def _file(self, path: str) -> bytes:
        content = self.files.get(path)
        if content is None:
            raise Refusal(FtpError.FAIL_ERRNO, errno.EISDIR if self._is_dir(path) else errno.ENOENT)
        return content

    def _is_dir(self, path: str) -> bool:
        prefix = path.rstrip("/") + "/"
        return path == "/" or any(p.startswith(prefix) for p in self.files)

    def _list(self, path: str, offset: int) -> bytes:
        """PX4's _workList: the entries from the offset-th, as many as fit; EOF when the offset is past them."""
        if not self._is_dir(path):
            raise Refusal(FtpError.FAIL_ERRNO, errno.ENOENT)
        prefix = path.rstrip("/") + "/"
        entries: dict[str, str] = {}
        for p, content in sorted(self.files.items()):
            if p.startswith(prefix):
                name, _, rest = p[len(prefix) :].partition("/")
                entries.setdefault(name, f"D{name}" if rest else f"F{name}\t{len(content)}")
        listed = list(entries.values())[offset:]
        if offset and not listed:
            raise Refusal(FtpError.EOF)
        out = b""
        for entry in listed:
            encoded = entry.encode() + b"\0"
            if len(out) + len(encoded) > MAX_DATA:
                break
            out += encoded
        return out

    def _reply(self, link: Link, target_system: int, seq: int, opcode: int, req_opcode: int, offset: int,
               data: bytes, burst_complete: bool = False) -> None:  # fmt: skip
        header = HEADER.pack(seq & 0xFFFF, 0, opcode, len(data), req_opcode, int(burst_complete), 0, offset)
        payload = (header + data).ljust(251, b"\0")
        self.ctx.send(link, self.ctx.msg.file_transfer_protocol_encode(0, target_system, 0, payload))


def _path(data: bytes) -> str:
    return _normal(data.split(b"\0", 1)[0].decode(errors="replace"))


def _normal(path: str) -> str:
    """An absolute path without '.', '..' or doubled slashes ('etc/x' and '/etc/./x' are '/etc/x')."""
    parts: list[str] = []
    for part in path.split("/"):
        if part == "..":
            if parts:
                parts.pop()
        elif part not in ("", "."):
            parts.append(part)
    return "/" + "/".join(parts)
