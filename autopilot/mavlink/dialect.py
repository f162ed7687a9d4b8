"""MAVLink common.xml messages that pymavlink's common dialect does not carry, defined as pymavlink defines its own.

PX4 speaks them (PROTOCOL_VERSION, the events protocol: EVENT, CURRENT_EVENT_SEQUENCE, REQUEST_EVENT,
RESPONSE_EVENT_ERROR, and COMPONENT_METADATA, from mavlink/message_definitions/v1.0/common.xml), and pymavlink
2.4's common dialect has none of them. Each class here is built from the message's fields in XML order as
pymavlink's generator builds its own: the wire order sorts the fields by type size, largest first (stable),
and CRC_EXTRA is the checksum of the name and of every field's type and name, each followed by a space, and of
an array's length (the MAVLink serialization spec, "CRC_EXTRA calculation"). The classes go into pymavlink's
map of the common dialect, so every parser of ours and of the tests decodes them.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

# type name -> (struct code, size in bytes)
TYPES = {
    "uint8_t": ("B", 1), "int8_t": ("b", 1), "char": ("s", 1), "uint16_t": ("H", 2), "int16_t": ("h", 2),
    "uint32_t": ("I", 4), "int32_t": ("i", 4), "float": ("f", 4), "uint64_t": ("Q", 8), "int64_t": ("q", 8),
    "double": ("d", 8),
}  # fmt: skip
Field = tuple[str, str, int]  # (type, name, array length; 0: not an array)


def crc_extra(name: str, fields: list[Field]) -> int:
    """The message's CRC_EXTRA from its fields in XML order."""
    crc = x25crc((name + " ").encode())
    for kind, field, length in _wire_order(fields):
        crc.accumulate_str(kind + " ")
        crc.accumulate_str(field + " ")
        if length:
            crc.accumulate([length])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def _wire_order(fields: list[Field]) -> list[Field]:
    return sorted(fields, key=lambda f: -TYPES[f[0]][1])


def define_message(msg_id: int, name: str, fields: list[Field]) -> type[mavlink.MAVLink_message]:
    """A pymavlink message class for this common.xml message, registered for decoding."""
    wire = _wire_order(fields)
    fieldnames = [f[1] for f in fields]
    codes = "".join(
        (f"{length}s" if kind == "char" else f"{length}{TYPES[kind][0]}") if length else TYPES[kind][0]
        for kind, _, length in wire
    )
    lengths = [length if length and kind != "char" else 1 for kind, _, length in wire]
    attributes = {
        "id": msg_id,
        "msgname": name,
        "fieldnames": fieldnames,
        "ordered_fieldnames": [f[1] for f in wire],
        "fieldtypes": [f[0] for f in fields],
        "fielddisplays_by_name": {},
        "fieldenums_by_name": {},
        "fieldunits_by_name": {},
        "format": "<" + codes,
        "native_format": bytearray("<" + "".join("c" if k == "char" else TYPES[k][0] for k, _, _ in wire), "ascii"),
        "orders": [wire.index(f) for f in fields],
        "lengths": lengths,
        "array_lengths": [f[2] for f in wire],
        "crc_extra": crc_extra(name, fields),
        "unpacker": struct.Struct("<" + codes),
        "instance_field": None,
        "instance_offset": -1,
    }

    def __init__(self, *values) -> None:
        mavlink.MAVLink_message.__init__(self, msg_id, name)
        self._fieldnames = fieldnames
        self._instance_field, self._instance_offset = None, -1
        for (kind, field, _), value in zip(fields, values, strict=True):
            if kind == "char":  # as pymavlink keeps a text: the bytes to pack, the text up to its first NUL
                raw = value if isinstance(value, bytes) else str(value).encode()
                setattr(self, f"_{field}_raw", raw)
                value = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
            setattr(self, field, value)

    def pack(self, mav: mavlink.MAVLink, force_mavlink1: bool = False) -> bytes:
        values = []
        for kind, field, length in wire:
            value = getattr(self, f"_{field}_raw" if kind == "char" else field)
            values.extend(value if length and kind != "char" else [value])
        return self._pack(mav, self.crc_extra, self.unpacker.pack(*values), force_mavlink1=force_mavlink1)

    cls = type(f"MAVLink_{name.lower()}_message", (mavlink.MAVLink_message,), {
        **attributes, "__init__": __init__, "pack": pack})  # fmt: skip
    mavlink.mavlink_map.setdefault(msg_id, cls)
    return mavlink.mavlink_map[msg_id]


PROTOCOL_VERSION = define_message(300, "PROTOCOL_VERSION", [
    ("uint16_t", "version", 0), ("uint16_t", "min_version", 0), ("uint16_t", "max_version", 0),
    ("uint8_t", "spec_version_hash", 8), ("uint8_t", "library_version_hash", 8),
])  # fmt: skip
EVENT = define_message(410, "EVENT", [
    ("uint8_t", "destination_component", 0), ("uint8_t", "destination_system", 0), ("uint32_t", "id", 0),
    ("uint32_t", "event_time_boot_ms", 0), ("uint16_t", "sequence", 0), ("uint8_t", "log_levels", 0),
    ("uint8_t", "arguments", 40),
])  # fmt: skip
CURRENT_EVENT_SEQUENCE = define_message(411, "CURRENT_EVENT_SEQUENCE", [
    ("uint16_t", "sequence", 0), ("uint8_t", "flags", 0),
])  # fmt: skip
REQUEST_EVENT = define_message(412, "REQUEST_EVENT", [
    ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0), ("uint16_t", "first_sequence", 0),
    ("uint16_t", "last_sequence", 0),
])  # fmt: skip
RESPONSE_EVENT_ERROR = define_message(413, "RESPONSE_EVENT_ERROR", [
    ("uint8_t", "target_system", 0), ("uint8_t", "target_component", 0), ("uint16_t", "sequence", 0),
    ("uint16_t", "sequence_oldest_available", 0), ("uint8_t", "reason", 0),
])  # fmt: skip
COMPONENT_METADATA = define_message(397, "COMPONENT_METADATA", [
    ("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100),
])  # fmt: skip
MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET = 1  # common.xml MAV_EVENT_CURRENT_SEQUENCE_FLAGS
MAV_EVENT_ERROR_REASON_UNAVAILABLE = 0  # common.xml MAV_EVENT_ERROR_REASON
