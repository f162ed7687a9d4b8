"""MAVLink 2 frames packed byte for byte as pymavlink packs them, in under a third of its time.

    data = pack_frame(msg, encoder)     # == msg.pack(encoder); the caller advances encoder.seq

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
The tests compare every message of the dialect (mavfleet.logs.frame_decoder reads them back).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.logs.mavlink_frames import HEADER_V2

_CRC = struct.Struct("<H")
_mcrf4xx = getattr(mavlink, "mcrf4xx", None)  # None without fastcrc: then pymavlink packs every frame
_fields: dict[type, Callable | None] = {}  # message class -> its payload fields in wire order, or None


def pack_frame(msg: mavlink.MAVLink_message, encoder: mavlink.MAVLink) -> bytes:
    """The frame msg.pack(encoder) gives (encoder's sequence number, system and component id)."""
    cls = type(msg)
    fields = _fields[cls] if cls in _fields else _wire_fields(cls)
    if fields is None or encoder.signing.sign_outgoing:
        return msg.pack(encoder)
    payload = cls.unpacker.pack(*fields(msg)).rstrip(b"\0") or b"\0"
    mid = cls.id
    frame = HEADER_V2.pack(0xFD, len(payload), 0, 0, encoder.seq, encoder.srcSystem, encoder.srcComponent,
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
