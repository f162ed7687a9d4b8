"""MAVLink frames packed and decoded by mavfleet are pymavlink's, byte for byte, for every message of the dialect."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.mavlink.frames import Payload, PayloadEncoder, pack_frame
from mavfleet.logs.frame_decoder import decode_frame, parse_buffer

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


def field_values(cls, rng: np.random.Generator, zeros: str) -> list:
    """Random fields in the order of the message's constructor; `zeros`: "none", "all", or "tail" (the last
    fields on the wire zero, which MAVLink 2 strips)."""
    wire = cls.ordered_fieldnames
    tail = set(wire[len(wire) // 2 :]) if zeros == "tail" else set()
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        length = cls.array_lengths[wire.index(name)]
        args.append(value(rng, kind, length, zeros == "all" or name in tail))
    return args


def message(cls, rng: np.random.Generator, zeros: str):
    """An instance with random fields (field_values)."""
    return cls(*field_values(cls, rng, zeros))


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


@pytest.mark.parametrize("zeros", ["none", "all", "tail"])
def test_every_message_the_payload_encoder_builds_packs_as_pymavlinks_own(zeros: str) -> None:
    """What an endpoint sends is built by PayloadEncoder: the frame must be the one pymavlink's x_encode gives,
    with every value given, and with some or all of the extensions left to their defaults."""
    rng = np.random.default_rng(5)
    theirs = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ours = PayloadEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    payloads = shortened = 0
    for cls in mavlink.mavlink_map.values():
        name = f"{cls.msgname.lower()}_encode"
        if not hasattr(mavlink.MAVLink, name):  # one of autopilot.mavlink.dialect's: it packs itself, as pymavlink's
            continue
        args = field_values(cls, rng, zeros)
        required = len(_required(name))
        for given in {len(args), required, (len(args) + required) // 2}:  # all, none or some of the defaults
            encoder.seq = int(rng.integers(0, 256))
            built = getattr(ours, name)(*args[:given])
            assert pack_frame(built, encoder) == getattr(theirs, name)(*args[:given]).pack(encoder), (name, given)
            payloads += isinstance(built, Payload)
            shortened += isinstance(built, Payload) and given < len(args)
    assert payloads > 150 and shortened > 5  # most messages are payloads; some leave extensions to defaults


def _required(name: str) -> set[str]:
    """The arguments of pymavlink's x_encode that have no default."""
    parameters = list(inspect.signature(getattr(mavlink.MAVLink, name)).parameters.values())[1:]
    return {p.name for p in parameters if p.default is inspect.Parameter.empty}


def test_a_payload_on_a_signed_link_is_pymavlinks_signed_frame_and_a_wrong_count_is_refused() -> None:
    def signed() -> mavlink.MAVLink:
        encoder = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
        encoder.signing.secret_key = bytes(range(32))
        encoder.signing.sign_outgoing = True
        encoder.signing.timestamp = 123456
        return encoder

    values = (1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    payload = PayloadEncoder(mavlink.MAVLink(None)).attitude_encode(*values)
    assert isinstance(payload, Payload) and payload.get_type() == "ATTITUDE"
    assert pack_frame(payload, signed()) == mavlink.MAVLink_attitude_message(*values).pack(signed())
    with pytest.raises(TypeError, match="attitude_encode"):
        PayloadEncoder(mavlink.MAVLink(None)).attitude_encode(*values[:-1])
    text = PayloadEncoder(mavlink.MAVLink(None)).statustext_encode(4, b"hello")  # text: pymavlink's own
    assert isinstance(text, mavlink.MAVLink_statustext_message)


def parser() -> mavlink.MAVLink:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True  # as the formation daemon's
    return p


def same_message(ours, theirs) -> bool:
    """The same type, fields, header, checksum and buffers (fields compared as packed, so NaN equals NaN)."""
    return (type(ours) is type(theirs) and ours.pack(parser()) == theirs.pack(parser())
            and vars(ours._header) == vars(theirs._header) and ours._crc == theirs._crc
            and ours._payload == theirs._payload and ours._msgbuf == theirs._msgbuf
            and ours._signed is theirs._signed is False and ours.get_srcSystem() == theirs.get_srcSystem())  # fmt: skip


@pytest.mark.parametrize("zeros", ["none", "all", "tail"])
def test_every_message_decodes_as_pymavlink_decodes_it(zeros: str) -> None:
    rng = np.random.default_rng(11)
    encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ours, theirs = parser(), parser()
    fast = arrays = texts = 0
    for cls in mavlink.mavlink_map.values():
        encoder.seq, encoder.srcSystem, encoder.srcComponent = (int(x) for x in rng.integers(0, 256, 3))
        data = message(cls, rng, zeros).pack(encoder)
        expected = theirs.parse_buffer(data)
        assert expected is not None and len(expected) == 1, cls.msgname
        decoded = decode_frame(data, ours)
        if decoded is None:  # single-field messages: the parser's
            assert len(cls.fieldnames) < 2, cls.msgname
            ours.parse_buffer(data)
            continue
        fast += 1
        arrays += any(cls.array_lengths)
        texts += "char" in cls.fieldtypes
        assert same_message(decoded, expected[0]), cls.msgname
        # each field as pymavlink gives it: a number, or an array's elements as a list
        mine, theirs_ = (tuple(getattr(m, f) for f in cls.fieldnames) for m in (decoded, expected[0]))
        assert mine == theirs_ and [type(v) for v in mine] == [type(v) for v in theirs_], cls.msgname
    # HIL_ACTUATOR_CONTROLS, SET_ATTITUDE_TARGET, ATTITUDE_QUATERNION among the arrays, STATUSTEXT, PARAM_VALUE and
    # DEBUG_FLOAT_ARRAY (the formation's plans) among the texts
    assert fast > 200 and arrays > 30 and texts > 25
    assert (ours.total_packets_received, ours.total_bytes_received) == (
        theirs.total_packets_received, theirs.total_bytes_received)  # fmt: skip


@pytest.mark.parametrize("text", [b"", b"x", b"fplan0", b"ab\0cd", b"\xff\xfe\x00\x01", b"p" * 10, b"q" * 50])
def test_any_text_decodes_as_pymavlink_decodes_it(text: bytes) -> None:
    """A NUL inside, bytes that are not ASCII, a field filled to its last byte (no NUL at all)."""
    encoder = mavlink.MAVLink(None, srcSystem=3, srcComponent=191)
    for msg in (mavlink.MAVLink_debug_float_array_message(7, text[:10], 3, [1.5] * 58),
                mavlink.MAVLink_statustext_message(2, text[:50], 9, 1),
                mavlink.MAVLink_param_value_message(text[:16], 0.25, 9, 2, 1)):  # fmt: skip
        data = msg.pack(encoder)
        ours, (theirs,) = decode_frame(data, parser()), parser().parse_buffer(data)
        assert ours is not None and same_message(ours, theirs), (msg.get_type(), text)
        assert ours.to_dict() == theirs.to_dict(), (msg.get_type(), text)
        raw = [f"_{name}_raw" for name, kind in zip(msg.fieldnames, msg.fieldtypes, strict=True) if kind == "char"]
        assert [getattr(ours, r) for r in raw] == [getattr(theirs, r) for r in raw], (msg.get_type(), text)


def test_frames_that_are_not_one_good_frame_are_left_to_pymavlink() -> None:
    encoder = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    good = pack_frame(mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), encoder)
    assert decode_frame(good, parser()) is not None
    bad_crc = good[:-1] + bytes((good[-1] ^ 1,))
    flipped = good[:12] + bytes((good[12] ^ 4,)) + good[13:]
    unknown = bytearray(good)
    unknown[7:10] = (0xFF, 0xFF, 0x0F)
    signer = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(range(32)), True
    signed = mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(signer)
    # a bad checksum, a flipped payload bit, an unknown id, two frames, a cut one, a trailing byte, a signed frame,
    # MAVLink 1's magic
    for data in (
        bad_crc,
        flipped,
        bytes(unknown),
        good + good,
        good[:-3],
        good + b"\0",
        signed,
        b"\xfe" + good[1:],
    ):
        assert decode_frame(data, parser()) is None, data
    assert parser().parse_buffer(bad_crc)[0].get_type() == "BAD_DATA"  # and pymavlink says what is wrong
    holding = parser()
    holding.parse_buffer(good[:7])  # part of a frame waits in the parser: the next bytes belong to it
    assert decode_frame(good, holding) is None
    keyed = parser()
    keyed.signing.secret_key = bytes(range(32))  # a parser that checks signatures refuses unsigned frames itself
    assert decode_frame(good, keyed) is None


def test_parse_buffer_gives_what_pymavlink_gives_for_any_datagram() -> None:
    encoder = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    att = pack_frame(mavlink.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0), encoder)
    text = mavlink.MAVLink_statustext_message(4, b"hello").pack(encoder)
    heartbeat = pack_frame(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3), encoder)
    bad = att[:-1] + bytes((att[-1] ^ 1,))
    overlong = att[:1] + bytes((att[1] + 6,)) + att[2:]  # its length byte reaches into the next frame
    ours, theirs = parser(), parser()
    # one frame, whole frames back to back (a coalescing UDP link's datagram), one the fast path leaves to
    # pymavlink among them, a bad one among them, cut ones, nothing
    several = (att + heartbeat + att, att + heartbeat + text, text + att + heartbeat, att + bad + heartbeat,
               heartbeat + att[:7], att + b"\0" + heartbeat, att + overlong + heartbeat)  # fmt: skip
    datagrams = (att, att + text, text, bad, b"", att[:5], att[5:], *several)
    for data in datagrams:
        mine, expected = parse_buffer(data, ours), theirs.parse_buffer(data) or []
        assert [m.get_type() for m in mine] == [m.get_type() for m in expected], data
        assert [m.get_msgbuf() for m in mine] == [m.get_msgbuf() for m in expected], data
        assert [m.to_dict() for m in mine] == [m.to_dict() for m in expected], data
        assert (ours.total_packets_received, ours.total_bytes_received, ours.buf_len()) == (
            theirs.total_packets_received, theirs.total_bytes_received, theirs.buf_len()), data  # fmt: skip
