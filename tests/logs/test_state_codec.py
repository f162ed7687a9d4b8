"""The vehicle state record: protobuf on the wire as the protobuf library and Foxglove read it."""

from __future__ import annotations

import math

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from mavfleet.logs import LogReader
from mavfleet.logs.state_codec import SCHEMA_NAME, VehicleState, decode_state, encode_fields, encode_state

STATE = {
    "time_us": 123_456_789,
    "position_ned_m": [1.0, 2.0, -5.0],
    "velocity_ned_m_s": [0.1, -0.2, 0.3],
    "euler_rad": [0.01, -0.02, 1.5],
    "rates_frd_rad_s": [0.001, 0.002, -0.003],
    "lat_deg": 47.397742,
    "lon_deg": 8.545594,
    "alt_m": 493.2,
    "rotor_rpm": [5600.0, 5610.0, 5590.0, 5605.0],
    "rotor_commands": [0.64, 0.65, 0.63, 0.64],
    "on_ground": False,
    "armed": True,
    "mode": "OFFBOARD",
    "euler_sp_rad": [0.0, 0.0, 1.5],
    "rates_sp_frd_rad_s": None,  # no rate setpoint yet
    "velocity_sp_ned_m_s": [1.0, None, 0.0],  # a free axis
}


def test_the_hand_written_wire_format_is_what_the_protobuf_library_reads() -> None:
    data = encode_state(STATE)
    m = VehicleState.FromString(data)
    assert m.time_us == STATE["time_us"] and m.mode == "OFFBOARD" and m.armed and not m.on_ground
    assert list(m.rotor_rpm) == STATE["rotor_rpm"] and list(m.position_ned_m) == STATE["position_ned_m"]
    assert len(m.rates_sp_frd_rad_s) == 0 and math.isnan(m.velocity_sp_ned_m_s[1])
    assert decode_state(data) == STATE  # None where JSON said null
    # the library's own encoding of the same message decodes the same
    assert decode_state(m.SerializeToString()) == STATE


@pytest.mark.parametrize("present", range(8))
def test_every_combination_of_setpoints_round_trips(present: int) -> None:
    """Each setpoint present or not gives its own record layout: all eight read back as written."""
    state = dict(STATE)
    for bit, (name, value) in enumerate({"euler_sp_rad": [0.1, -0.2, 0.3], "rates_sp_frd_rad_s": [1.0, 2.0, 3.0],
                                         "velocity_sp_ned_m_s": [4.0, None, 6.0]}.items()):  # fmt: skip
        state[name] = value if present >> bit & 1 else None
    assert decode_state(encode_state(state)) == state


def test_a_vehicle_with_other_than_four_rotors_is_encoded_by_the_library() -> None:
    six = {**STATE, "rotor_rpm": [5600.0] * 6, "rotor_commands": [0.6] * 6}
    assert decode_state(encode_state(six)) == six


@pytest.mark.parametrize("mode", ["AUTO.LOITER", "", "M" * 200])
def test_every_mode_name_round_trips(mode: str) -> None:
    out = decode_state(encode_fields(1, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.0, 0.0, 0.0, (0.0,) * 4,
                                     (0.0,) * 4, True, False, mode, None, None, None))  # fmt: skip
    assert out["mode"] == mode[:127] and out["on_ground"] and out["euler_sp_rad"] is None


def test_a_recorded_state_decodes_with_the_schema_the_file_carries(tmp_path) -> None:
    """What Foxglove does: build the message type from the FileDescriptorSet in the log's schema record."""
    from mavfleet.logs.recorder import McapRecorder

    path = tmp_path / "s.mcap"
    rec = McapRecorder(path)
    rec.state(STATE["time_us"], 1, encode_state(STATE))
    rec.close()
    log = LogReader(path)
    (message,) = [m for m in log.messages() if m.topic == "/vehicle1/state"]
    assert message.encoding == "protobuf"
    (schema,) = [s for s in log.schemas.values() if s.name == SCHEMA_NAME]
    assert schema.encoding == "protobuf"
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(SCHEMA_NAME))
    decoded = cls.FromString(message.data)
    assert decoded.time_us == STATE["time_us"] and list(decoded.euler_rad) == STATE["euler_rad"]
    assert message.decode() == STATE
