"""The MAVLink parameter protocol over the autopilot's ParameterStore.

Integers travel with PX4's bytewise encoding (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
the float field carries the int32's bytes. Index order and count are fixed.
"""

from __future__ import annotations

import struct
from collections import deque

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.params import PARAMS, ParamDef, ParameterError, ParameterStore

M = mavlink
INT_TYPES = {M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16,
             M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8}  # fmt: skip
LIST_BURST = 20  # PARAM_VALUEs per update while streaming the list


def encode_value(d: ParamDef, value: float) -> tuple[float, int]:
    """(param_value, param_type) as it goes on the wire."""
    if d.is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0], M.MAV_PARAM_TYPE_INT32
    return float(value), M.MAV_PARAM_TYPE_REAL32


def decode_value(d: ParamDef, wire_value: float, wire_type: int) -> float:
    if wire_type in INT_TYPES:
        return struct.unpack("<i", struct.pack("<f", wire_value))[0]
    return wire_value


class ParamService:
    """The parameter protocol over the autopilot's parameter store."""

    def __init__(self, ctx: ServiceContext, store: ParameterStore) -> None:
        self.ctx = ctx
        self.store = store
        self._index = {d.name: i for i, d in enumerate(PARAMS)}
        self.pending: deque[tuple[Link, int]] = deque()  # (link, index) of the PARAM_VALUEs a list still owes

    def handlers(self) -> dict[str, Handler]:
        return {"PARAM_REQUEST_LIST": self._list, "PARAM_REQUEST_READ": self._read, "PARAM_SET": self._set}

    def _list(self, link: Link, msg) -> None:  # a pymavlink message
        self.pending.extend((link, i) for i in range(len(PARAMS)))

    def _read(self, link: Link, msg) -> None:
        i = msg.param_index if msg.param_index >= 0 else self._index.get(_name(msg.param_id), -1)
        if 0 <= i < len(PARAMS):
            self._send(link, i)
        else:
            self.ctx.refused()  # counted, and not said: PX4's mavlink_parameters.cpp stays silent on an unknown name

    def update(self) -> None:
        """The next LIST_BURST values of a list being sent (the endpoint calls it while `pending`)."""
        for _ in range(min(LIST_BURST, len(self.pending))):
            link, i = self.pending.popleft()
            self._send(link, i)

    def _set(self, link: Link, msg) -> None:
        name = _name(msg.param_id)
        i = self._index.get(name)
        if i is None:
            self.ctx.refused()  # as PX4: no answer, no text
            return
        d = PARAMS[i]
        try:
            self.store.set(name, decode_value(d, msg.param_value, msg.param_type))
        except ParameterError as exc:
            self.ctx.refuse(str(exc))
            self._send(link, i)  # echo the unchanged value, as PX4 does
            return
        self.ctx.broadcast(self._value(i))  # every link learns of a change

    def _send(self, link: Link, i: int) -> None:
        self.ctx.send(link, self._value(i))

    def _value(self, i: int):  # a PARAM_VALUE message
        d = PARAMS[i]
        value, ptype = encode_value(d, self.store[d.name])
        return self.ctx.msg.param_value_encode(d.name.encode(), value, ptype, len(PARAMS), i)


def _name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
