"""MAVLink 2 frames decoded as pymavlink decodes them, in under half its time.

    messages = parse_buffer(data, parser)   # == parser.parse_buffer(data) or [], faster for whole good frames
    msg = decode_frame(data, parser)        # that frame's message, or None: the parser must take data

The frame layout of the MAVLink spec ("Packet Serialization", mavlink.io/en/guide/serialization.html),
read back as pymavlink's `MAVLink.decode` reads it: the payload zero-filled to the message's full length
(MAVLink 2 strips trailing zeros), unpacked by the message's Struct and put in the order of its constructor
(pymavlink's `orders`), the checksum over all but the magic with the message's CRC_EXTRA (fastcrc's
CRC-16/MCRF4XX, as pymavlink), a text field's bytes without their trailing NULs, as pymavlink hands them to the
constructor. A frame with a bad checksum, a signature, other incompat flags, MAVLink 1, an unknown id, trailing
bytes, or a parser holding part of an earlier frame is left to pymavlink, which says what is wrong. A telemetry
frame: 2.8 us here, 6.2 in pymavlink warm and 13 inside the paper run. The vehicles' endpoints, the formation
daemon's clients and its plan buses read with it, so it lives on the shared floor; it takes the dialect from
the parser, so it loads no pymavlink of its own. The tests compare every message of the dialect.
"""

from __future__ import annotations

import operator
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavfleet.logs.mavlink_frames import HEADER_V2, v2_frame_size

if TYPE_CHECKING:
    from pymavlink.dialects.v20.common import MAVLink, MAVLink_message

# per parser class (a dialect's MAVLink): its checksum and header class, and per message id the message class
# and a getter of its constructor arguments from its wire values, or None where pymavlink must decode
_dialects: dict[type, tuple[Callable | None, type, dict[int, tuple[type, Callable] | None]]] = {}


def parse_buffer(data: bytes, parser: MAVLink) -> list[MAVLink_message]:
    """What `parser.parse_buffer(data)` returns, as a list (empty for none). The frames of a datagram of several
    (as ArduPilot, MAVProxy and mavfleet's UDP links send them) are taken one by one: a whole good one through
    decode_frame, or, if that leaves it (a message of one field), through the parser alone, which ends it as it
    would in the stream; from the first frame that is not whole and good on, the rest goes to the parser."""
    one = decode_frame(data, parser)
    if one is not None:
        return [one]
    n = len(data)
    end = v2_frame_size(data, 0) if n > 2 else n
    if end >= n or parser.buf_len():  # one frame decode_frame left, or part of an earlier one waits
        return parser.parse_buffer(data) or []
    out: list[MAVLink_message] = []
    start = 0
    while start < n:
        piece = data[start:end]
        msg = decode_frame(piece, parser)
        if msg is not None:
            out.append(msg)
        elif end <= n and _good_frame(piece, parser):
            out.extend(parser.parse_buffer(piece) or [])
        else:
            out.extend(parser.parse_buffer(data[start:]) or [])
            return out
        start = end
        end = start + v2_frame_size(data, start) if start + 2 < n else n
    return out


def _good_frame(data: bytes, parser: MAVLink) -> bool:
    """data is one whole unsigned MAVLink 2 frame of a message of the parser's dialect, with a good checksum:
    the parser decodes it whole, and holds nothing after it."""
    if data[0] != 0xFD or data[2] or len(data) != data[1] + 12:
        return False
    crc16 = (_dialects.get(type(parser)) or _dialect(type(parser)))[0]
    cls = sys.modules[type(parser).__module__].mavlink_map.get(data[7] | data[8] << 8 | data[9] << 16)
    return (
        crc16 is not None
        and cls is not None
        and crc16(data[1:-2] + bytes((cls.crc_extra,)), 0xFFFF) == (data[-2] | data[-1] << 8)
    )


def decode_frame(data: bytes, parser: MAVLink) -> MAVLink_message | None:
    """The message `parser.parse_buffer(data)` would return if data is exactly one whole unsigned MAVLink 2 frame
    of a message of two fields or more and a good checksum, and the parser holds nothing of an earlier frame (its
    byte and packet counts advance as pymavlink's would); None for anything else, which the parser must take."""
    if len(data) < 12 or data[0] != 0xFD or data[2] or len(data) != data[1] + 12 or parser.buf_len():
        return None
    _, size, incompat, compat, seq, sysid, compid, low, high = HEADER_V2.unpack_from(data)
    msg_id = low | high << 16
    crc16, header, plans = _dialects.get(type(parser)) or _dialect(type(parser))
    plan = plans[msg_id] if msg_id in plans else _plan(plans, type(parser), msg_id)
    if plan is None or crc16 is None or parser.signing.secret_key is not None:
        return None
    cls, order = plan
    crc = data[-2] | data[-1] << 8
    if crc16(data[1:-2] + bytes((cls.crc_extra,)), 0xFFFF) != crc:
        return None
    full = cls.unpacker.size
    payload = data[10:-2]
    values = cls.unpacker.unpack(payload + bytes(full - size) if size < full else payload[:full])
    msg = cls(*order(values))
    msg._signed = False
    msg._msgbuf = bytearray(data)
    msg._payload = bytearray(data[6:-2])  # as pymavlink keeps it
    msg._crc = crc
    msg._header = header(msg_id, incompat, compat, size, seq, sysid, compid)
    parser.total_bytes_received += len(data)
    parser.total_packets_received += 1
    return msg


def _dialect(parser_class: type) -> tuple[Callable | None, type, dict]:
    """The parser's dialect module's fastcrc CRC-16/MCRF4XX (None without fastcrc: pymavlink decodes every
    frame then) and header class, and an empty table of message plans."""
    dialect = sys.modules[parser_class.__module__]
    _dialects[parser_class] = entry = (getattr(dialect, "mcrf4xx", None), dialect.MAVLink_header, {})
    return entry


def _plan(plans: dict, parser_class: type, msg_id: int) -> tuple[type, Callable] | None:
    """The message's class and a getter of its constructor arguments from its wire values (pymavlink's `orders`),
    if it has two or more fields; else None."""
    cls = sys.modules[parser_class.__module__].mavlink_map.get(msg_id)
    lengths = getattr(cls, "lengths", None)
    usable = cls is not None and lengths is not None and len(lengths) > 1
    text = [i for i, kind in enumerate(cls.fieldtypes) if kind == "char"] if usable else []
    plans[msg_id] = plan = (cls, _arguments(cls.orders, lengths, text)) if usable else None
    return plan


def _arguments(orders: list[int], lengths: list[int], text: list[int]) -> Callable[[tuple], tuple | list]:
    """A getter of a message's constructor arguments from its wire values, as pymavlink's decode takes them: field
    i is wire field orders[i], one value, or, for an array (lengths > 1), a list of its elements; a text field (at
    the positions `text`, one value of bytes on the wire) without its trailing NULs."""
    if sum(lengths) == len(lengths):
        get = operator.itemgetter(*orders)
    else:
        starts = [sum(lengths[:k]) for k in range(len(lengths))]  # each wire field's first value
        plan = [(starts[k], lengths[k]) for k in orders]

        def get(values: tuple) -> list:
            return [values[start] if n == 1 else list(values[start : start + n]) for start, n in plan]

    if not text:
        return get

    def with_text(values: tuple) -> list:
        arguments = list(get(values))
        for i in text:
            arguments[i] = arguments[i].rstrip(b"\0")
        return arguments

    return with_text
