"""pymavlink's mavutil against a live fleet: heartbeat, PX4 modes, parameters, commands, bad input."""

from __future__ import annotations

import math
import os
import random
import socket
import struct
import subprocess
import time
from itertools import pairwise
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.params import PARAMS
from tests.interop.conftest import fleet_process, mavutil_connection, sitl_command

SPEED = 5.0


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    with fleet_process(tmp_path_factory.mktemp("fleet"), "--count", "2", "--first-instance", "5", speed=SPEED) as f:
        yield f


_connections: dict[int, mavutil.mavfile] = {}


def connect(instance: int) -> mavutil.mavfile:
    """The API link of an instance, one socket per port for the module, drained of old messages."""
    m = _connections.get(instance)
    if m is None:
        m = _connections[instance] = mavutil_connection(f"udpin:127.0.0.1:{14540 + instance}")
        assert m.wait_heartbeat(timeout=10), "no heartbeat"
    while m.recv_match(blocking=False) is not None:
        pass
    return m


@pytest.fixture(scope="module", autouse=True)
def close_connections():
    yield
    for m in _connections.values():
        m.close()
    _connections.clear()


def collect(m: mavutil.mavfile, types: set[str], timeout_s: float = 5.0) -> dict:
    """The first message of each type in `types` (whatever order they come in)."""
    got: dict = {}
    deadline = time.monotonic() + timeout_s
    while set(got) != types and time.monotonic() < deadline:
        msg = m.recv_match(type=list(types - set(got)), blocking=True, timeout=0.5)
        if msg is not None:
            got[msg.get_type()] = msg
    assert set(got) == types, f"only {sorted(got)} of {sorted(types)}"
    return got


def test_heartbeat_and_px4_modes(fleet) -> None:
    m = connect(5)
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    assert hb.get_srcSystem() == 6 and hb.get_srcComponent() == 1  # instance 5 -> sysid 6, autopilot compid 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    mapping = m.mode_mapping()
    assert {"LOITER", "MISSION", "RTL", "LAND", "OFFBOARD", "TAKEOFF", "POSCTL"} <= set(mapping)
    assert m.flightmode == "LOITER"
    assert hb.system_status == mavlink.MAV_STATE_STANDBY


def test_full_parameter_download(fleet) -> None:
    m = connect(5)
    m.param_fetch_all()
    deadline = time.monotonic() + 15
    while len(m.params) < len(PARAMS) and time.monotonic() < deadline:
        m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1)
    assert set(m.params) == {p.name for p in PARAMS}
    assert m.params["MPC_XY_VEL_MAX"] == pytest.approx(12.0)


def test_parameter_set_echoes_type_and_refuses_out_of_range(fleet) -> None:
    m = connect(6)
    m.mav.param_set_send(7, 1, b"MPC_XY_CRUISE", 4.5, mavlink.MAV_PARAM_TYPE_REAL32)
    pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5, condition="PARAM_VALUE.param_id=='MPC_XY_CRUISE'")
    assert pv.param_value == pytest.approx(4.5) and pv.param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert pv.param_count == len(PARAMS) and 0 <= pv.param_index < len(PARAMS)
    m.mav.param_set_send(7, 1, b"MPC_XY_CRUISE", 99.0, mavlink.MAV_PARAM_TYPE_REAL32)
    got = collect(m, {"PARAM_VALUE", "STATUSTEXT"})
    assert got["PARAM_VALUE"].param_value == pytest.approx(4.5), "an out-of-range value must change nothing"
    assert "outside allowed range" in got["STATUSTEXT"].text


def test_integer_parameter_travels_bytewise(fleet) -> None:
    m = connect(5)
    m.mav.param_request_read_send(6, 1, b"IMU_GYRO_RATEMAX", -1)
    pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
    assert pv.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 250


def test_commands_ack_to_sender_and_refuse_with_reason(fleet) -> None:
    m = connect(5)
    m.mav.command_long_send(6, 0, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # unknown command, target compid 0
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
    assert ack.command == 31999 and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ack.target_system == 250
    m.mav.command_long_send(6, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, 1e6)
    got = collect(m, {"COMMAND_ACK", "STATUSTEXT"})
    assert got["COMMAND_ACK"].result == mavlink.MAV_RESULT_DENIED
    assert "Takeoff denied: altitude" in got["STATUSTEXT"].text


def test_autopilot_version_and_message_interval(fleet) -> None:
    m = connect(5)
    m.mav.command_long_send(
        6, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
    )
    ver = m.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
    for cap in ("MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "MAVLINK2", "SET_POSITION_TARGET_LOCAL_NED",
                "SET_ATTITUDE_TARGET", "FTP"):  # fmt: skip
        assert ver.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    # stream HIL_STATE_QUATERNION (ground truth) at 10 Hz of simulation time
    m.mav.command_long_send(6, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, 100_000, 0, 0, 0, 0, 0)
    assert m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5).result == mavlink.MAV_RESULT_ACCEPTED
    first = m.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=5)
    times = [first.time_usec]
    for _ in range(5):
        times.append(m.recv_match(type="HIL_STATE_QUATERNION", blocking=True, timeout=5).time_usec)
    gaps = [b - a for a, b in pairwise(times)]
    assert all(abs(g - 100_000) <= 4_000 for g in gaps), gaps  # simulation time, whatever --speed
    m.mav.command_long_send(6, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, -1, 0, 0, 0, 0, 0)


def test_ping_and_timesync_answered(fleet) -> None:
    m = connect(5)
    m.mav.ping_send(123456, 7, 0, 0)
    pong = m.recv_match(type="PING", blocking=True, timeout=5, condition="PING.target_system==250")
    assert pong.seq == 7 and pong.target_system == 250
    m.mav.timesync_send(0, 987654321)
    ts = m.recv_match(type="TIMESYNC", blocking=True, timeout=5, condition="TIMESYNC.tc1!=0")
    assert ts.ts1 == 987654321


def test_bad_input_is_dropped_counted_and_vehicle_keeps_answering(fleet) -> None:
    m = connect(6)
    target = ("127.0.0.1", 14580 + 6)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = random.Random(1)
    enc = mavlink.MAVLink(None, srcSystem=251, srcComponent=1)
    good = enc.command_long_encode(7, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0).pack(enc)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    enc1 = mavlink.MAVLink(None, srcSystem=251, srcComponent=1)
    enc1.WIRE_PROTOCOL_VERSION = "1.0"
    v1 = enc1.heartbeat_encode(6, 8, 0, 0, 0).pack(enc1, force_mavlink1=True)
    other = enc.command_long_encode(99, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc)
    for _ in range(20):
        raw.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))), target)
        raw.sendto(good[: rng.randrange(1, len(good) - 1)], target)  # truncated
        raw.sendto(bytes(bad_crc), target)
        raw.sendto(v1, target)
        raw.sendto(other, target)  # for sysid 99
    nan_setpoint = enc.set_position_target_local_ned_encode(
        0, 7, 1, 1, 0b110111111000, math.nan, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
    )
    absurd = enc.set_position_target_local_ned_encode(0, 7, 1, 1, 0b110111000111, 0, 0, 0, 1e6, 0, 0, 0, 0, 0, 0, 0)
    nan_cmd = enc.command_long_encode(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0)
    for frame in (nan_setpoint.pack(enc), absurd.pack(enc), nan_cmd.pack(enc)):
        raw.sendto(frame, target)
    time.sleep(2.0)
    # still answering, and saying what it dropped (drain what queued up while we slept: at 5x
    # the telemetry overflows the client's socket buffer in a second and the answer would be lost)
    m = connect(6)
    m.mav.command_long_send(7, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                            0, 0, 0, 0, 0, 0)  # fmt: skip
    assert m.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=5)
    status = m.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
    assert status.errors_comm >= 60, status  # bad CRC, garbage, truncated and MAVLink 1 frames
    assert status.errors_count1 >= 3, status  # the NaN and the absurd setpoint, the NaN command
    assert not m.messages["HEARTBEAT"].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # the sysid-99 arm was ignored


def test_port_in_use_is_named(tmp_path: Path) -> None:
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 14580 + 20))
    try:
        proc = subprocess.run(
            [
                *sitl_command(),
                "--count",
                "1",
                "--first-instance",
                "20",
                "--duration",
                "5",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    finally:
        blocker.close()
    assert proc.returncode != 0
    assert "UDP port 14600 on 127.0.0.1 is already in use" in proc.stderr + proc.stdout
