"""A ULog writer: PX4's log file format, as its documentation specifies it (docs.px4.io, dev_log/ulog_file_format).

    with open(path, "wb") as f:
        w = UlogWriter(f, start_us=0)
        pos = w.add_format("vehicle_local_position", [("uint64_t", "timestamp"), ("float", "x")])
        w.info("char[3]", "sys_name", "PX4")  # any "type name" and value
        w.parameter("MPC_XY_VEL_MAX", 12.0, is_int=False)
        w.begin_data()                          # the definitions end here; A, D, L, P and S messages follow
        w.subscribe(pos)                        # the topic's 'A' message: it is logged from now on
        w.data(pos, (1_000_000, 1.5))
        w.log(6, 1_000_000, "Takeoff detected")

Little-endian throughout. The file header: the magic "ULog" 0x01 0x12 0x35, version 1, the start timestamp (us);
then the flag bits ('B', first); the definitions ('F' formats "name:type field;...", 'I' information, 'P'
parameters); then the data ('A' add-logged, 'D' data, 'L' logging with its level as an ASCII digit, 'P' a changed
parameter, 'S' sync). A format's first field is `uint64_t timestamp` (us since boot), as every PX4 topic's.
"""

from __future__ import annotations

import struct
from typing import BinaryIO

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
         "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}  # fmt: skip
_HEADER = struct.Struct("<HB")  # msg_size, msg_type


class UlogError(ValueError):
    """A format or a value the ULog format cannot hold; the message names it."""


def field_struct(fields: list[tuple[str, str]]) -> struct.Struct:
    """The packed little-endian layout of a format's fields ("float[3]" is three floats)."""
    code = "<"
    for kind, name in fields:
        base, _, count = kind.partition("[")
        if base not in TYPES:
            raise UlogError(f"field {name!r}: type {kind!r} is not a ULog type ({', '.join(TYPES)})")
        n = int(count.rstrip("]")) if count else 1
        code += f"{n}s" if base == "char" else TYPES[base] * n
    return struct.Struct(code)


class UlogWriter:
    """Writes one ULog file to a binary stream, definitions first, then data."""

    def __init__(self, f: BinaryIO, start_us: int = 0) -> None:
        self._f = f
        self._formats: dict[str, tuple[list[tuple[str, str]], struct.Struct]] = {}
        self._ids: dict[str, int] = {}
        self._in_data = False
        f.write(MAGIC + bytes((VERSION,)) + struct.pack("<Q", start_us))
        self._message(b"B", bytes(8) + bytes(8) + bytes(24))  # no compat, incompat flags, no appended data

    def _message(self, kind: bytes, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise UlogError(f"a {kind.decode()} message of {len(payload)} bytes (at most 65535)")
        self._f.write(_HEADER.pack(len(payload), kind[0]) + payload)

    # -- definitions -------------------------------------------------------------------------------
    def add_format(self, name: str, fields: list[tuple[str, str]]) -> str:
        """A topic's format (its first field `uint64_t timestamp`); returns its name, for subscribe and data."""
        if self._in_data:
            raise UlogError(f"format {name!r}: formats belong to the definitions, before begin_data()")
        if not fields or fields[0] != ("uint64_t", "timestamp"):
            raise UlogError(f"format {name!r}: its first field must be uint64_t timestamp")
        self._formats[name] = (fields, field_struct(fields))
        text = f"{name}:" + "".join(f"{kind} {field};" for kind, field in fields)
        self._message(b"F", text.encode())
        return name

    def info(self, kind: str, key: str, value: str | bytes | int | float) -> None:
        """An information message ('I'): "char[len] key" with a string, or a number of a ULog type."""
        raw = value.encode() if isinstance(value, str) else value
        if kind == "char[]":
            kind = f"char[{len(raw)}]"
        key_text = f"{kind} {key}".encode()
        body = raw if isinstance(raw, bytes) else field_struct([(kind, key)]).pack(raw)
        self._message(b"I", bytes((len(key_text),)) + key_text + body)

    def parameter(self, name: str, value: float, is_int: bool) -> None:
        """A parameter ('P'), int32_t or float as PX4 types them; in the data section, a change at that point."""
        kind = "int32_t" if is_int else "float"
        key = f"{kind} {name}".encode()
        body = struct.pack("<i", int(value)) if is_int else struct.pack("<f", value)
        self._message(b"P", bytes((len(key),)) + key + body)

    # -- data --------------------------------------------------------------------------------------
    def begin_data(self) -> None:
        self._in_data = True

    def subscribe(self, name: str, multi_id: int = 0) -> None:
        """The topic's 'A' message: its data messages carry the id it is given here."""
        if name not in self._formats:
            raise UlogError(f"topic {name!r} has no format")
        msg_id = self._ids[name] = len(self._ids)
        self._message(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode())

    def data(self, name: str, values: tuple) -> None:
        fields, layout = self._formats[name]
        try:
            body = layout.pack(*values)
        except struct.error as exc:
            raise UlogError(f"topic {name!r}: {exc} (fields {[f for _, f in fields]})") from None
        self._message(b"D", struct.pack("<H", self._ids[name]) + body)

    def log(self, level: int, timestamp_us: int, text: str) -> None:
        """A logged string ('L'): level 0 (emergency) .. 7 (debug), as an ASCII digit, as PX4 writes it."""
        self._message(
            b"L", bytes((ord("0") + max(0, min(7, level)),)) + struct.pack("<Q", timestamp_us) + text.encode()
        )

    def sync(self) -> None:
        self._message(b"S", SYNC_MAGIC)
