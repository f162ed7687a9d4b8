"""MAVLink 2 frames packed byte for byte as pymavlink packs them, in under a third of its time, and decoded as
pymavlink decodes them, in a fifth.

    data = pack_frame(msg, encoder)     # == msg.pack(encoder); the caller advances encoder.seq
    msg = decode_frame(data, parser)    # == parser.parse_buffer(data)[0] for one whole frame, else None

pymavlink's `MAVLink_message.pack` builds a header object, a bytearray and a CRC object for every
frame and strips the payload's trailing zeros in a Python loop: 2.96 us an ATTITUDE frame warm
against 0.84 here (timeit), and 2-4 us more per vehicle-tick in `python -m mavfleet.tools.bench.tick`
run with pymavlink's pack swapped back in (three pairs of runs). Here an unsigned frame is the
message's own payload Struct (pymavlink's, its fields in wire order), one header pack and the CRC
pymavlink itself uses (fastcrc's CRC-16/MCRF4XX), as the MAVLink spec lays a frame out ("Packet
Serialization", mavlink.io/en/guide/serialization.html): magic 0xFD, payload length, incompat and
compat flags, sequence, system and component id, a 24-bit message id, the payload without its
trailing zero bytes (at least one), then the checksum over all but the magic, with the message's
CRC_EXTRA. Signed frames, and messages with array or text fields, are packed by pymavlink itself.

Decoding is that layout read back, as pymavlink's `MAVLink.decode` reads it: the payload zero-filled to the
message's full length, unpacked by its Struct and put in the order of its constructor (`orders`); a frame
with a bad checksum, a signature, other incompat flags, MAVLink 1, an unknown id, array or text fields,
trailing bytes, or a parser holding part of an earlier frame is left to pymavlink, which says what is wrong
(a ground station's parse of a telemetry frame: 13 us in pymavlink, 2.5 here).
The tests compare every message of the dialect, both ways.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

_HEADER = struct.Struct("<BBBBBBBHB")  # magic, length, incompat, compat, seq, sysid, compid, msgid low 16, high 8
_CRC = struct.Struct("<H")
_mcrf4xx = getattr(mavlink, "mcrf4xx", None)  # None without fastcrc: then pymavlink packs every frame
_fields: dict[type, Callable | None] = {}  # message class -> its payload fields in wire order, or None
_orders: dict[int, Callable | None] = {}  # message id -> wire values to constructor order, or None


def pack_frame(msg: mavlink.MAVLink_message, encoder: mavlink.MAVLink) -> bytes:
    """The frame msg.pack(encoder) gives (encoder's sequence number, system and component id)."""
    cls = type(msg)
    fields = _fields[cls] if cls in _fields else _wire_fields(cls)
    if fields is None or encoder.signing.sign_outgoing:
        return msg.pack(encoder)
    payload = cls.unpacker.pack(*fields(msg)).rstrip(b"\0") or b"\0"
    mid = cls.id
    frame = _HEADER.pack(0xFD, len(payload), 0, 0, encoder.seq, encoder.srcSystem, encoder.srcComponent,
                         mid & 0xFFFF, mid >> 16) + payload  # fmt: skip
    return frame + _CRC.pack(_mcrf4xx(frame[1:] + bytes((cls.crc_extra,)), 0xFFFF))


def _wire_fields(cls: type) -> Callable | None:
    """A getter of the message's fields in wire order, if they are all scalars (pymavlink's generated pack
    passes exactly these attributes to its Struct then); None for the rest."""
    names = getattr(cls, "ordered_fieldnames", None)
    lengths = getattr(cls, "array_lengths", None)
    scalar = names and lengths is not None and len(names) > 1 and not any(lengths) and hasattr(cls, "unpacker")
    _fields[cls] = getter = operator.attrgetter(*names) if scalar and _mcrf4xx is not None else None
    return getter


def decode_frame(data: bytes, parser: mavlink.MAVLink) -> mavlink.MAVLink_message | None:
    """The message `parser.parse_buffer(data)` would return if data is exactly one whole unsigned MAVLink 2 frame
    of a message with scalar fields and a good checksum, and the parser holds nothing of an earlier frame (its
    byte and packet counts advance as pymavlink's would); None for anything else, which the parser must take."""
    if len(data) < 12 or data[0] != 0xFD or data[2] or len(data) != data[1] + 12 or parser.buf_len():
        return None
    _, size, incompat, compat, seq, sysid, compid, low, high = _HEADER.unpack_from(data)
    msg_id = low | high << 16
    order = _orders[msg_id] if msg_id in _orders else _constructor_order(msg_id)
    if order is None or parser.signing.secret_key is not None:
        return None
    cls = mavlink.mavlink_map[msg_id]
    crc = data[-2] | data[-1] << 8
    if _mcrf4xx(data[1:-2] + bytes((cls.crc_extra,)), 0xFFFF) != crc:
        return None
    full = cls.unpacker.size
    payload = data[10:-2]
    values = cls.unpacker.unpack(payload + bytes(full - size) if size < full else payload[:full])
    msg = cls(*order(values))
    msg._signed = False
    msg._msgbuf = bytearray(data)
    msg._payload = bytearray(data[6:-2])  # as pymavlink keeps it
    msg._crc = crc
    msg._header = mavlink.MAVLink_header(msg_id, incompat, compat, size, seq, sysid, compid)
    parser.total_bytes_received += len(data)
    parser.total_packets_received += 1
    return msg


def _constructor_order(msg_id: int) -> Callable | None:
    """A getter of a message's constructor arguments from its wire values (pymavlink's `orders`), if its fields
    are all scalars and there are two or more; None for the rest and for ids the dialect does not know."""
    cls = mavlink.mavlink_map.get(msg_id)
    lengths = getattr(cls, "lengths", None)
    scalar = cls is not None and lengths is not None and len(lengths) > 1 and sum(lengths) == len(lengths)
    _orders[msg_id] = getter = operator.itemgetter(*cls.orders) if scalar and _mcrf4xx is not None else None
    return getter
