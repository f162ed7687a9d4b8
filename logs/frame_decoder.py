"""MAVLink 2 frames decoded as pymavlink decodes them, in under half its time.

    msg = decode_frame(data, parser)    # == parser.parse_buffer(data)[0] for one whole good frame, else None

The frame layout of the MAVLink spec ("Packet Serialization", mavlink.io/en/guide/serialization.html),
read back as pymavlink's `MAVLink.decode` reads it: the payload zero-filled to the message's full length
(MAVLink 2 strips trailing zeros), unpacked by the message's Struct and put in the order of its constructor
(pymavlink's `orders`), the checksum over all but the magic with the message's CRC_EXTRA (fastcrc's
CRC-16/MCRF4XX, as pymavlink). A frame with a bad checksum, a signature, other incompat flags, MAVLink 1,
an unknown id, array or text fields, trailing bytes, or a parser holding part of an earlier frame is left
to pymavlink, which says what is wrong. A telemetry frame: 2.8 us here, 6.2 in pymavlink warm and 13 inside
the paper run. Both the vehicles' endpoints and the formation daemon's clients read with it, so it lives
on the shared floor; it takes the dialect from the parser, so it loads no pymavlink of its own. The tests
compare every message of the dialect.
"""

from __future__ import annotations

import operator
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavfleet.logs.mavlink_frames import HEADER_V2

if TYPE_CHECKING:
    from pymavlink.dialects.v20.common import MAVLink, MAVLink_message

# per parser class (a dialect's MAVLink), per message id: its class and a getter of its constructor arguments
# from its wire values, or None where pymavlink must decode
_plans: dict[type, dict[int, tuple[type, Callable] | None]] = {}


def decode_frame(data: bytes, parser: MAVLink) -> MAVLink_message | None:
    """The message `parser.parse_buffer(data)` would return if data is exactly one whole unsigned MAVLink 2 frame
    of a message with scalar fields and a good checksum, and the parser holds nothing of an earlier frame (its
    byte and packet counts advance as pymavlink's would); None for anything else, which the parser must take."""
    if len(data) < 12 or data[0] != 0xFD or data[2] or len(data) != data[1] + 12 or parser.buf_len():
        return None
    _, size, incompat, compat, seq, sysid, compid, low, high = HEADER_V2.unpack_from(data)
    msg_id = low | high << 16
    plans = _plans.get(type(parser)) or _plans.setdefault(type(parser), {})
    plan = plans[msg_id] if msg_id in plans else _plan(plans, type(parser), msg_id)
    if plan is None or parser.signing.secret_key is not None:
        return None
    cls, order = plan
    dialect = sys.modules[type(parser).__module__]
    crc = data[-2] | data[-1] << 8
    if dialect.mcrf4xx(data[1:-2] + bytes((cls.crc_extra,)), 0xFFFF) != crc:
        return None
    full = cls.unpacker.size
    payload = data[10:-2]
    values = cls.unpacker.unpack(payload + bytes(full - size) if size < full else payload[:full])
    msg = cls(*order(values))
    msg._signed = False
    msg._msgbuf = bytearray(data)
    msg._payload = bytearray(data[6:-2])  # as pymavlink keeps it
    msg._crc = crc
    msg._header = dialect.MAVLink_header(msg_id, incompat, compat, size, seq, sysid, compid)
    parser.total_bytes_received += len(data)
    parser.total_packets_received += 1
    return msg


def _plan(plans: dict, parser_class: type, msg_id: int) -> tuple[type, Callable] | None:
    """The message's class and a getter of its constructor arguments from its wire values (pymavlink's `orders`),
    if its fields are all scalars and there are two or more, and the dialect has fastcrc's CRC; else None."""
    dialect = sys.modules[parser_class.__module__]
    cls = dialect.mavlink_map.get(msg_id)
    lengths = getattr(cls, "lengths", None)
    scalar = cls is not None and lengths is not None and len(lengths) > 1 and sum(lengths) == len(lengths)
    fast = scalar and getattr(dialect, "mcrf4xx", None) is not None
    plans[msg_id] = plan = (cls, operator.itemgetter(*cls.orders)) if fast else None
    return plan
