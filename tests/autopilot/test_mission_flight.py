"""Missions flown as PX4 flies them: a LAND item away from the vehicle, RTL to the nearest rally point,
DO_JUMP and NAV_LOITER_UNLIM; POSCTL refused without manual control. A real vehicle behind its endpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from tests.autopilot.test_endpoint import Client, upload
from tests.conformance.px4 import events

LAT, LON = 473977420, 85455940
DEG_PER_M = 1e7 / 111_320.0
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def at(north_m: float, east_m: float = 0.0) -> tuple[int, int]:
    return LAT + round(north_m * DEG_PER_M), LON + round(east_m * DEG_PER_M / math.cos(math.radians(LAT / 1e7)))


def item(cmd: int, north_m: float = 0.0, alt: float = 5.0, params=(0, 0, 0, 0), east_m: float = 0.0):
    x, y = at(north_m, east_m)
    return (REL, cmd, params, x, y, alt)


@pytest.fixture
def client() -> Client:
    return Client().ready()


def start(c: Client) -> None:
    c.vehicle.arm()
    c.send(c.enc.command_long_encode(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    assert c.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED


def track(c: Client, seconds: float) -> np.ndarray:
    """Truth (north, east, down, horizontal speed) at 25 Hz."""
    rows = []
    for _ in range(round(seconds * 25)):
        c.run(10)
        p, v = c.vehicle.truth_local(), c.vehicle.truth.velocity_ned_m_s
        rows.append((*p, math.hypot(v[0], v[1])))
    return np.asarray(rows)


def test_a_land_item_away_is_flown_at_altitude_and_cruise_speed_then_straight_down(client: Client) -> None:
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), item(M.MAV_CMD_NAV_LAND, north_m=30.0, alt=0.0)]
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    t = track(client, 45)
    cruise = client.vehicle.params["MPC_XY_CRUISE"]
    assert t[:, 3].max() < cruise * 1.1, f"{t[:, 3].max():.1f} m/s horizontally (cruise {cruise} m/s)"
    away = t[:, 0] < 29.0  # still short of the land point
    climbed = np.argmax(t[:, 2] < -4.5)
    assert (t[climbed:][away[climbed:]][:, 2] < -4.0).all(), "it came down before reaching the land point"
    assert not client.vehicle.armed and abs(t[-1, 0] - 30.0) < 1.0 and t[-1, 2] > -0.2


def test_rtl_goes_to_the_nearest_rally_point_and_lands_there(client: Client) -> None:
    rally = [(REL, M.MAV_CMD_NAV_RALLY_POINT, (0, 0, 0, 0), *at(40.0), 10.0)]
    assert upload(client, rally, M.MAV_MISSION_TYPE_RALLY).type == M.MAV_MISSION_ACCEPTED
    plan = [
        item(M.MAV_CMD_NAV_TAKEOFF),
        item(M.MAV_CMD_NAV_WAYPOINT, north_m=35.0),
        item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    t = track(client, 90)
    assert not client.vehicle.armed
    assert abs(t[-1, 0] - 40.0) < 1.0, f"landed {t[-1, 0]:.1f} m north: home is 0, the rally point 40"
    # 5 m from the rally point, within RTL_MIN_DIST: the return height is the cone's (RTL_CONE_ANG 45 deg: 5 m),
    # not RTL_RETURN_ALT, and never below where it was (PX4's RTL::computeReturnAltitude)
    assert -5.6 < t[:, 2].min() < -4.5


def test_do_jump_repeats_and_then_goes_on(client: Client) -> None:
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), item(M.MAV_CMD_NAV_WAYPOINT, north_m=5.0),
            item(M.MAV_CMD_NAV_WAYPOINT, north_m=10.0), (REL, M.MAV_CMD_DO_JUMP, (1, 2, 0, 0), 0, 0, 0.0),
            item(M.MAV_CMD_NAV_WAYPOINT, north_m=0.0, east_m=5.0)]  # fmt: skip
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    reached = []
    for _ in range(250 * 80):
        reached += [m.seq for m in client.run() if m.get_type() == "MISSION_ITEM_REACHED"]
        if reached and reached[-1] == 4:
            break
    order = [s for k, s in enumerate(reached) if k == 0 or s != reached[k - 1]]  # without PX4's re-sends
    assert order == [0, 1, 2, 1, 2, 1, 2, 4], reached


def test_a_reached_item_is_said_again_ten_times_a_second_apart(client: Client) -> None:
    """PX4's mavlink_mission.cpp: MISSION_ITEM_REACHED once, then another 10 times at 1 Hz."""
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), item(M.MAV_CMD_NAV_LOITER_UNLIM, north_m=0.0)]
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    heard = []
    for _ in range(250 * 30):
        heard += [(client.vehicle.sim.time_us / 1e6, m.seq) for m in client.run()
                  if m.get_type() == "MISSION_ITEM_REACHED"]  # fmt: skip
    zero = [t for t, seq in heard if seq == 0]
    assert len(zero) == 11, heard
    gaps = [b - a for a, b in zip(zero, zero[1:], strict=False)]
    assert all(abs(g - 1.0) < 0.05 for g in gaps), gaps


def test_a_jump_to_nowhere_is_refused(client: Client) -> None:
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), (REL, M.MAV_CMD_DO_JUMP, (9, 1, 0, 0), 0, 0, 0.0)]
    assert upload(client, plan).type == M.MAV_MISSION_ERROR


def test_loiter_unlim_holds_until_told_otherwise(client: Client) -> None:
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), item(M.MAV_CMD_NAV_LOITER_UNLIM, north_m=8.0),
            item(M.MAV_CMD_NAV_WAYPOINT, north_m=0.0)]  # fmt: skip
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    t = track(client, 40)
    assert np.abs(t[-250:, 0] - 8.0).max() < 0.3, "left the unlimited loiter"
    client.send(client.enc.mission_set_current_encode(1, 1, 2))
    t = track(client, 15)
    assert abs(t[-1, 0]) < 0.5  # went on to the next item when told


def test_posctl_is_selectable_on_the_ground_and_arming_in_it_needs_manual_control_input(client: Client) -> None:
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_the_automatic_modes_keep_their_speed_limits_in_the_worst_case(client: Client) -> None:
    """A long climbing diagonal, a steep dive, then RTL from 60 m with a high return altitude: every
    metre of it within MPC_XY_CRUISE horizontally and MPC_Z_V_AUTO_UP/DN vertically (10 % margin for
    the loop's own overshoot)."""
    p = client.vehicle.params
    p.set("RTL_RETURN_ALT", 25.0)
    plan = [item(M.MAV_CMD_NAV_TAKEOFF), item(M.MAV_CMD_NAV_WAYPOINT, north_m=60.0, east_m=20.0, alt=30.0),
            item(M.MAV_CMD_NAV_WAYPOINT, north_m=60.0, east_m=25.0, alt=3.0),
            item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)]  # fmt: skip
    assert upload(client, plan).type == M.MAV_MISSION_ACCEPTED
    start(client)
    h, up, down = [], [], []
    for _ in range(250 * 150):
        client.run()
        v = client.vehicle.truth.velocity_ned_m_s
        h.append(math.hypot(v[0], v[1]))
        up.append(-v[2])
        down.append(v[2])
        if not client.vehicle.armed:
            break
    assert not client.vehicle.armed, "the flight did not end"
    assert max(h) < 1.1 * p["MPC_XY_CRUISE"], max(h)
    assert max(up) < 1.1 * p["MPC_Z_V_AUTO_UP"], max(up)
    assert max(down) < 1.1 * p["MPC_Z_V_AUTO_DN"], max(down)


def sticks(c: Client, x: int = 0, y: int = 0, z: int = 500, r: int = 0, seconds: float = 1.0) -> None:
    for _ in range(round(seconds * 25)):  # 25 Hz, as QGroundControl's virtual joystick
        c.send(c.enc.manual_control_encode(1, x, y, z, r, 0))
        c.run(10)


def test_posctl_flies_on_manual_control_sticks_and_holds_when_they_centre(client: Client) -> None:
    client.vehicle.arm()
    client.vehicle.takeoff(5.0)
    client.run(250 * 8)
    sticks(client, seconds=0.5)
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0))
    sticks(client, seconds=0.2)
    assert [m.result for m in client.inbox if m.get_type() == "COMMAND_ACK"][-1] == M.MAV_RESULT_ACCEPTED
    start = np.asarray(client.vehicle.truth_local())
    yaw = client.vehicle.truth.euler_rad[2]
    sticks(client, x=500, seconds=4.0)  # half forward: 5 m/s at MPC_VEL_MANUAL 10
    moved = np.asarray(client.vehicle.truth_local()) - start
    heading = np.array([math.cos(yaw), math.sin(yaw)])
    assert moved[:2] @ heading > 10.0, moved  # forward along the heading
    v = client.vehicle.truth.velocity_ned_m_s
    assert math.hypot(v[0], v[1]) == pytest.approx(4.44, abs=0.6)  # (0.5 - 0.1) / 0.9 of 10 m/s
    sticks(client, seconds=5.0)  # centred: stop and hold
    held = np.asarray(client.vehicle.truth_local())
    sticks(client, seconds=3.0)
    assert np.linalg.norm(np.asarray(client.vehicle.truth_local()) - held) < 0.3
    sticks(client, z=1000, seconds=2.0)  # full throttle: climb
    assert client.vehicle.truth_local()[2] < held[2] - 3.0
    client.run(250 * 2)  # the sticks stop coming: manual control lost -> NAV_RCL_ACT 2, return
    # PX4's failsafe framework says it with its event and "Failsafe activated" (framework.cpp, notifyUser)
    assert events(client).count("manual control loss: switching to RTL") == 1
    assert [m.text for m in client.inbox if m.get_type() == "STATUSTEXT"].count("Failsafe activated\t") == 1
    from mavfleet.autopilot import FlightMode

    assert client.vehicle.mode is FlightMode.AUTO_RTL
