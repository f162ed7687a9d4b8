"""The compiled streams' frames are pymavlink's frames of what the messages mean, byte for byte.

Each expected message is built here with pymavlink's x_encode from the snapshot's values, as the MAVLink message
and PX4's stream of it define the fields (the relative altitude above home, the heading in centidegrees, the
velocity in the body frame, the type mask of the setpoint's NaN axes ...), then packed by pymavlink: the compiled
frame must be that frame.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mathutil import rotate_inv
from mavfleet.autopilot.mavlink import stream_packer as P
from mavfleet.autopilot.mavlink.links import MAX_DATAGRAM_BYTES
from tests.autopilot.jit_cases import compiled_and_python

NAN = math.nan


def snapshot(rng: np.random.Generator, armed: bool = True, free_axes: tuple[int, ...] = ()) -> np.ndarray:
    """A vehicle in flight, its values drawn from rng: every part present; the setpoint's `free_axes` NaN."""
    s = np.zeros(P.SNAPSHOT_SLOTS + P.MAX_VALUES)
    q = rng.normal(size=4)
    s[P.T_US] = int(rng.integers(10**6, 10**11))
    s[P.EST], s[P.POS_VALID], s[P.EST_T_US] = 1.0, 1.0, s[P.T_US] - 4000
    s[P.POS : P.POS + 3] = rng.normal(0, 50, 3)
    s[P.VEL : P.VEL + 3] = rng.normal(0, 5, 3)
    s[P.QUAT : P.QUAT + 4] = q / np.linalg.norm(q)
    s[P.RATES : P.RATES + 3] = rng.normal(0, 1, 3)
    s[P.EULER : P.EULER + 3] = rng.uniform(-math.pi, math.pi, 3)  # a negative yaw as often as not
    s[P.GEO] = 1.0
    s[P.LAT_LON_ALT : P.LAT_LON_ALT + 3] = rng.uniform(-80, 80), rng.uniform(-179, 179), rng.uniform(-100, 4000)
    s[P.HOME_D] = rng.normal(0, 3)
    s[P.TRAJECTORY] = 1.0
    s[P.SP_POS : P.SP_POS + 11] = rng.normal(0, 10, 11)
    for axis in free_axes:
        s[P.SP_POS + axis] = NAN
    s[P.ATTITUDE_SP] = 1.0
    s[P.SP_QUAT : P.SP_QUAT + 4] = s[P.QUAT : P.QUAT + 4]
    s[P.SP_THRUST] = -rng.uniform(0, 1)  # PX4's thrust points up: negative
    s[P.RATES_SP : P.RATES_SP + 3] = rng.normal(0, 1, 3)
    s[P.ARMED] = armed
    s[P.THRUST] = rng.uniform(0, 1)
    s[P.OUTPUTS] = 4
    s[P.COMMANDS : P.COMMANDS + 4] = -0.2, 0.3, 0.999, 1.7  # outside [0, 1] clamped
    return s


def expected(mav: M.MAVLink, kind: int, s: np.ndarray) -> M.MAVLink_message:
    """The message of `kind` from the vehicle in the snapshot, as MAVLink and PX4 define its fields."""
    boot_ms = int(s[P.T_US]) // 1000
    pos, vel = s[P.POS : P.POS + 3].tolist(), s[P.VEL : P.VEL + 3].tolist()
    quat, rates = s[P.QUAT : P.QUAT + 4].tolist(), s[P.RATES : P.RATES + 3].tolist()
    roll, pitch, yaw = s[P.EULER : P.EULER + 3].tolist()
    lat, lon, alt = s[P.LAT_LON_ALT : P.LAT_LON_ALT + 3].tolist()
    home_d = float(s[P.HOME_D])
    if kind == P.ATTITUDE:
        return mav.attitude_encode(boot_ms, roll, pitch, yaw, *rates)
    if kind == P.ATTITUDE_QUATERNION:
        return mav.attitude_quaternion_encode(boot_ms, *quat, *rates, [0.0] * 4)
    if kind == P.LOCAL_POSITION_NED:
        return mav.local_position_ned_encode(boot_ms, *pos, *vel)
    if kind == P.GLOBAL_POSITION_INT:
        heading = round(math.degrees(yaw) % 360.0 * 100) % 36000
        return mav.global_position_int_encode(boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
                                              round((home_d - pos[2]) * 1000), *(round(x * 100) for x in vel),
                                              heading)  # fmt: skip
    if kind == P.POSITION_TARGET_LOCAL_NED:
        sp = s[P.SP_POS : P.SP_POS + 11].tolist()
        mask = sum(1 << i for i in range(9) if math.isnan(sp[i]))
        mask |= (1024 if math.isnan(sp[9]) else 0) | (2048 if math.isnan(sp[10]) else 0)
        return mav.position_target_local_ned_encode(boot_ms, M.MAV_FRAME_LOCAL_NED, mask, *sp)
    if kind == P.ATTITUDE_TARGET:
        return mav.attitude_target_encode(boot_ms, 0, s[P.SP_QUAT : P.SP_QUAT + 4].tolist(),
                                          *s[P.RATES_SP : P.RATES_SP + 3].tolist(), abs(s[P.SP_THRUST]))  # fmt: skip
    if kind == P.SERVO_OUTPUT_RAW:
        commands = s[P.COMMANDS : P.COMMANDS + int(s[P.OUTPUTS])].tolist()
        pwm = [int(150 + 850 * min(max(c, 0.0), 1.0) + 0.5) if s[P.ARMED] else 0 for c in commands]
        return mav.servo_output_raw_encode(int(s[P.T_US]) % 2**32, 0, *pwm, *[0] * (16 - len(pwm)))
    if kind == P.ODOMETRY:
        body = rotate_inv(tuple(quat), tuple(vel))
        cov = [NAN] + [0.0] * 20
        return mav.odometry_encode(int(s[P.EST_T_US]), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *pos, quat,
                                   *body, *rates, cov, cov, 0, M.MAV_ESTIMATOR_TYPE_AUTOPILOT, 0)  # fmt: skip
    if kind == P.ALTITUDE:
        return mav.altitude_encode(int(s[P.T_US]), alt, alt, -pos[2], home_d - pos[2], NAN, NAN)
    if kind == P.VFR_HUD:
        speed = math.hypot(vel[0], vel[1])
        heading = round(math.degrees(yaw) % 360.0) % 360
        return mav.vfr_hud_encode(speed, speed, heading, round(s[P.THRUST] * 100), alt, -vel[2])
    if kind == P.TIMESYNC:
        return mav.timesync_encode(0, int(s[P.T_US]) * 1000)
    assert kind == P.SYSTEM_TIME
    return mav.system_time_encode(0, boot_ms)


def packed(s: np.ndarray, kind: int, seq: int, sysid: int, compid: int) -> bytes:
    return P.pack_one(s, int(s[P.T_US]), kind, seq, sysid, compid)


@pytest.mark.parametrize("seed", range(6))
def test_each_compiled_message_is_pymavlinks_frame_of_the_vehicles_values(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = snapshot(rng, armed=seed % 2 == 0, free_axes=tuple(rng.choice(9, seed, replace=False).tolist()))
    mav = M.MAVLink(None, srcSystem=int(rng.integers(1, 256)), srcComponent=1)
    for kind, name in enumerate(P.COMPILED):
        mav.seq = int(rng.integers(0, 256))
        frame = packed(s, kind, mav.seq, mav.srcSystem, mav.srcComponent)
        assert frame == expected(mav, kind, s).pack(mav), name


def test_a_message_with_nothing_to_say_is_not_sent() -> None:
    s = snapshot(np.random.default_rng(1))
    s[P.GEO] = 0.0  # no origin yet
    for kind in (P.GLOBAL_POSITION_INT, P.ALTITUDE, P.VFR_HUD):
        assert packed(s, kind, 0, 1, 1) == b""
    assert packed(s, P.LOCAL_POSITION_NED, 0, 1, 1)
    s[P.POS_VALID] = 0.0
    for kind in (P.LOCAL_POSITION_NED, P.ODOMETRY):
        assert packed(s, kind, 0, 1, 1) == b""
    assert packed(s, P.ATTITUDE, 0, 1, 1)
    s[P.EST] = s[P.TRAJECTORY] = s[P.ATTITUDE_SP] = 0.0
    for kind in (P.ATTITUDE, P.ATTITUDE_QUATERNION, P.POSITION_TARGET_LOCAL_NED, P.ATTITUDE_TARGET):
        assert packed(s, kind, 0, 1, 1) == b""
    for kind in (P.SERVO_OUTPUT_RAW, P.TIMESYNC, P.SYSTEM_TIME):  # these always have something to say
        assert packed(s, kind, 0, 1, 1)


def test_a_value_that_is_not_finite_is_zero_in_an_integer_field() -> None:
    s = snapshot(np.random.default_rng(2))
    s[P.LAT_LON_ALT] = NAN
    msg = M.MAVLink(None).decode(bytearray(packed(s, P.GLOBAL_POSITION_INT, 0, 1, 1)))
    assert msg.lat == 0 and msg.lon == round(s[P.LAT_LON_ALT + 1] * 1e7)


def test_every_compiled_message_at_once_fits_one_datagram() -> None:
    s = snapshot(np.random.default_rng(3))
    total = sum(len(packed(s, kind, 0, 1, 1)) for kind in range(len(P.COMPILED)))
    assert total <= P.FRAMES_CAPACITY <= MAX_DATAGRAM_BYTES


def test_a_due_stream_is_built_once_moved_to_its_next_time_and_a_python_one_listed() -> None:
    s = snapshot(np.random.default_rng(4))
    schedule = np.zeros((1, 4, 3), np.int64)
    schedule[0, P.KINDS_ROW] = P.ATTITUDE, P.PYTHON, P.GLOBAL_POSITION_INT
    schedule[0, P.INTERVALS_ROW] = 10_000, 1_000_000, 20_000
    schedule[0, P.DUE_ROW] = 0, 0, 30_000
    io = np.zeros((1, 4), np.int64)
    io[0, P.SEQ] = 255
    out = np.zeros((1, P.FRAMES_CAPACITY), np.uint8)
    due = P.stream_due(s, 4_000, schedule, io, out, 7, 1, P.LAYOUT, *P.float_bits())
    assert schedule[0, P.DUE_ROW].tolist() == [10_000, 1_000_000, 30_000]  # the two due moved on, the third not
    # the earliest anything is due; that GLOBAL_POSITION_INT reads the geodetic slots; no stream reads the others
    assert due == (10_000, 30_000, 1_004_000, 1_004_000)
    size, frames, waiting, seq = io[0].tolist()
    assert (frames, waiting, seq) == (1, 1, 0) and schedule[0, P.PYTHON_DUE_ROW, 0] == 1
    mav = M.MAVLink(None, srcSystem=7, srcComponent=1)
    mav.seq = 255  # the frame is the snapshot's ATTITUDE, numbered from the link's 255
    assert out[0, :size].tobytes() == expected(mav, P.ATTITUDE, s).pack(mav)
    P.stream_due(s, 25_000, schedule, io, out, 7, 1, P.LAYOUT, *P.float_bits())  # late: due from now, not from when due
    assert schedule[0, P.DUE_ROW, 0] == 25_000 and io[0, P.FRAMES] == 1


CASES = """
import json
import numpy as np
from mavfleet.autopilot.mavlink import stream_packer as P
frames = []
for seed, s in enumerate(json.loads({snapshots!r})):
    s = np.array(s)
    frames += [P.pack_one(s, int(s[P.T_US]), kind, seed, 1, 1).hex() for kind in range(len(P.COMPILED))]
print(json.dumps(frames))
"""


def test_the_compiled_streams_give_the_frames_their_python_gives() -> None:
    snapshots = [snapshot(np.random.default_rng(seed), armed=seed != 1, free_axes=(seed, 4)) for seed in range(3)]
    snapshots[2][P.LAT_LON_ALT] = NAN  # a value that is not finite, in an integer field
    compiled, python = compiled_and_python(CASES.format(snapshots=json.dumps([s.tolist() for s in snapshots])))
    assert compiled == python and len(compiled) == 3 * len(P.COMPILED) and all(compiled)
