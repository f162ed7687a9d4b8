"""MAVLink 2 frames packed byte for byte as pymavlink packs them, faster.

    data = pack_frame(msg, encoder)     # == msg.pack(encoder); the caller advances encoder.seq

pymavlink's `MAVLink_message.pack` builds a header object, a bytearray and a CRC object for every
frame and strips the payload's trailing zeros in a Python loop, on every frame a vehicle sends. Here an
unsigned frame is the
message's own payload Struct (pymavlink's, its fields in wire order, an array's elements one by one),
one header pack and the CRC pymavlink itself uses (fastcrc's CRC-16/MCRF4XX), as the MAVLink spec
lays a frame out ("Packet Serialization", mavlink.io/en/guide/serialization.html): magic 0xFD,
payload length, incompat and compat flags, sequence, system and component id, a 24-bit message id,
the payload without its trailing zero bytes (at least one), then the checksum over all but the magic,
with the message's CRC_EXTRA. Signed frames, and messages with text fields, are packed by pymavlink itself.
The tests compare every message of the dialect (mavfleet.logs.frame_decoder reads them back).

    out = PayloadEncoder(mav)           # mav: a pymavlink MAVLink
    msg = out.attitude_encode(...)      # pymavlink's x_encode methods, each with pymavlink's arguments
    data = pack_frame(msg, encoder)     # the same frame as pymavlink's message packed

An endpoint builds what it sends with a PayloadEncoder: a message without text comes back as a Payload,
its fields packed once for all the links it goes to, where pymavlink builds a message object that
pack_frame would pack again for every link. Any other message is pymavlink's.
"""

from __future__ import annotations

import functools
import inspect
import operator
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.logs.mavlink_frames import HEADER_V2, v2_frame_size

_CRC = struct.Struct("<H")
# the header after the magic: what the checksum covers, with the payload
_HEAD = struct.Struct("<" + HEADER_V2.format[2:])
_mcrf4xx = getattr(mavlink, "mcrf4xx", None)  # None without fastcrc: then pymavlink packs every frame
_fields: dict[type, Callable | None] = {}  # message class -> the getter of its payload's values, or None
_ids: dict[type, tuple[int, int, bytes]] = {}  # message class -> its id's low 16 and high 8 bits, its CRC_EXTRA


class Payload:
    """A message without text as it goes on the wire, for any number of links: its pymavlink class, its
    payload (the fields in wire order, packed, without the trailing zero bytes) and the values it was built
    from, in the order of the class's x_encode method (all of them, its extensions' defaults included)."""

    __slots__ = ("cls", "payload", "values")

    def __init__(self, cls: type, payload: bytes, values: tuple) -> None:
        self.cls, self.payload, self.values = cls, payload, values

    def message(self) -> mavlink.MAVLink_message:
        """pymavlink's message of the same values."""
        return self.cls(*self.values)

    def get_type(self) -> str:
        return self.cls.msgname


class PayloadEncoder:
    """pymavlink's x_encode methods (MAVLink.heartbeat_encode and the rest), giving a Payload for a message
    without text and pymavlink's message for any other; pack_frame packs either."""

    def __init__(self, mav: mavlink.MAVLink) -> None:
        self._mav = mav

    def __getattr__(self, name: str) -> Callable:  # the first call of each x_encode only: kept on the instance
        build = _payload_builder(name) or getattr(self._mav, name)
        setattr(self, name, build)
        return build


@functools.cache  # one function per message for every endpoint
def _payload_builder(name: str) -> Callable | None:
    """x_encode for a message without text, as a function that packs its payload; None for any other.

    The function is generated, as collections.namedtuple generates its classes: x_encode's own parameters and
    defaults, and one call of the message's Struct with the fields in wire order, an array's elements one by one
    (pymavlink's pack indexes them, v[0] ... v[n - 1]; a shorter array raises IndexError, as there)."""
    cls = getattr(mavlink, f"MAVLink_{name.removesuffix('_encode')}_message", None)
    if not name.endswith("_encode") or cls is None or _wire_fields(cls) is None:
        return None
    parameters = list(inspect.signature(getattr(mavlink.MAVLink, name)).parameters.values())[1:]  # after self
    if [p.name for p in parameters] != cls.fieldnames:
        return None
    namespace = {"Payload": Payload, "cls": cls, "pack": cls.unpacker.pack}
    signature = []
    for i, p in enumerate(parameters):
        if p.default is inspect.Parameter.empty:
            signature.append(p.name)
        else:
            namespace[f"_default{i}"] = p.default
            signature.append(f"{p.name}=_default{i}")
    wire = []
    for field, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        wire += [f"{field}[{k}]" for k in range(length)] if length else [field]
    values = ", ".join(p.name for p in parameters)
    source = (f"def {name}({', '.join(signature)}):\n"
              f"    return Payload(cls, pack({', '.join(wire)}).rstrip(b'\\0') or b'\\0', ({values},))\n")  # fmt: skip
    exec(source, namespace)  # noqa: S102 - our own source, from pymavlink's field names
    return namespace[name]


def pack_frame(msg: mavlink.MAVLink_message | Payload, encoder: mavlink.MAVLink) -> bytes:
    """The frame msg.pack(encoder) gives (encoder's sequence number, system and component id)."""
    cls = type(msg)
    if cls is Payload:
        if encoder.signing.sign_outgoing:
            return msg.message().pack(encoder)
        cls, payload = msg.cls, msg.payload
    else:
        fields = _fields[cls] if cls in _fields else _wire_fields(cls)
        if fields is None or encoder.signing.sign_outgoing:
            return msg.pack(encoder)
        payload = cls.unpacker.pack(*fields(msg)).rstrip(b"\0") or b"\0"
    ids = _ids.get(cls)
    if ids is None:
        ids = _ids[cls] = (cls.id & 0xFFFF, cls.id >> 16, bytes((cls.crc_extra,)))
    low, high, extra = ids
    body = _HEAD.pack(len(payload), 0, 0, encoder.seq, encoder.srcSystem, encoder.srcComponent, low, high) + payload
    return b"\xfd" + body + _CRC.pack(_mcrf4xx(extra, _mcrf4xx(body, 0xFFFF)))


def split_frames(data: bytes) -> list[bytes]:
    """Our own MAVLink 2 frames run together (the compiled streams'), one by one, each as long as its header
    says (logs.mavlink_frames.v2_frame_size). A recorded datagram, which may hold anything, is
    logs.mavlink_frames.split_frames's to read."""
    out, at = [], 0
    while at < len(data):
        end = at + v2_frame_size(data, at)
        out.append(data[at:end])
        at = end
    return out


def _wire_fields(cls: type) -> Callable | None:
    """A getter of the values the message's Struct packs, in wire order, if it has no text (pymavlink's generated
    pack passes exactly these attributes, arrays element by element); None for the rest."""
    names = getattr(cls, "ordered_fieldnames", None)
    lengths = getattr(cls, "array_lengths", None)
    packable = names and lengths is not None and len(names) > 1 and hasattr(cls, "unpacker") and _mcrf4xx is not None
    getter = None
    if packable and "char" not in cls.fieldtypes:
        get = operator.attrgetter(*names)
        getter = get if not any(lengths) else lambda msg: _spread(get(msg), lengths)
    _fields[cls] = getter
    return getter


def _spread(values: tuple, lengths: list[int]) -> list:
    """The fields' values (in wire order) as the Struct packs them, an array field's elements one by one, as
    pymavlink's pack indexes them (v[0] ... v[n - 1]); a shorter array leaves the Struct short of values: it raises."""
    out = []
    for value, n in zip(values, lengths, strict=True):
        if n:
            out.extend(value[:n])
        else:
            out.append(value)
    return out
