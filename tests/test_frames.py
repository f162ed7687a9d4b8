"""MAVLink frames packed by mavfleet are pymavlink's, byte for byte, for every message of the dialect."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.mavlink.frames import pack_frame

RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
          "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int64_t": (-2**63, 2**63 - 1),
          "uint64_t": (0, 2**64 - 1)}  # fmt: skip


def value(rng: np.random.Generator, kind: str, length: int, zero: bool):
    if kind == "char":
        return b"" if zero else bytes(rng.integers(97, 123, int(rng.integers(1, length + 1))).tolist())
    low, high = RANGES.get(kind, (0, 0))
    one = (lambda: 0) if zero else (lambda: float(rng.normal(0, 100)) if kind in ("float", "double") else
                                    low + int(rng.integers(0, 2**62)) % (high - low + 1))  # fmt: skip
    return [one() for _ in range(length)] if length else one()


def message(cls, rng: np.random.Generator, zeros: str):
    """An instance with random fields; `zeros`: "none", "all", or "tail" (the last fields on the wire zero,
    which MAVLink 2 strips)."""
    wire = cls.ordered_fieldnames
    tail = set(wire[len(wire) // 2 :]) if zeros == "tail" else set()
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = cls.array_lengths[wire.index(name)]
        args.append(value(rng, kind, length, zeros == "all" or name in tail))
    return cls(*args)


@pytest.mark.parametrize("zeros", ["none", "all", "tail"])
def test_every_message_packs_as_pymavlink_packs_it(zeros: str) -> None:
    rng = np.random.default_rng(7)
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    fast = 0
    for cls in mavlink.mavlink_map.values():
        msg = message(cls, rng, zeros)
        encoder.seq, encoder.srcSystem, encoder.srcComponent = (int(x) for x in rng.integers(0, 256, 3))
        ours = pack_frame(msg, encoder)
        assert ours == msg.pack(encoder), cls.msgname
        fast += not any(cls.array_lengths)
    assert fast > 100  # most messages take the fast path, not pymavlink's


def test_a_signed_link_is_packed_by_pymavlink_with_its_signature() -> None:
    encoder = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    encoder.signing.secret_key = bytes(range(32))
    encoder.signing.sign_outgoing = True
    msg = mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    first = pack_frame(msg, encoder)
    assert first[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(first) == 10 + first[1] + 2 + 13  # the signature
