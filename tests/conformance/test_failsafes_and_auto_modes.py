"""The offboard-loss failsafe, the end of a mission and a return near home as PX4 v1.15 flies them.

After PX4's src/modules/commander/failsafe/failsafe.cpp (checkModeFallback: COM_OBL_RC_ACT, and without
manual control NAV_RCL_ACT) and framework.cpp ("Failsafe activated"; the fallback clears when the setpoints
come back), src/modules/mavlink/streams/HEARTBEAT.hpp (MAV_STATE_CRITICAL in a failsafe),
src/modules/navigator/mission_base.cpp ("Mission finished, loitering") and rtl.cpp / rtl_direct.cpp
(computeReturnAltitude, "RTL: start return at ...").
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.modes import FlightMode
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from tests.autopilot.test_endpoint import Client, upload
from tests.conformance.px4 import command, events, heartbeat, hover, mode_of, set_mode, texts

NAN = math.nan
LAT, LON = 473977420, 85455940


@pytest.fixture
def client() -> Client:
    return Client().ready()


def offboard_hover(c: Client) -> TrajectorySetpoint:
    hover(c)
    here = TrajectorySetpoint.hold(tuple(c.vehicle.truth_local()), NAN)
    for _ in range(25):
        c.vehicle.autopilot.set_offboard(here)
        c.run()
    assert set_mode(c, FlightMode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
    return here


def run_until(c: Client, done, ticks: int) -> list:
    got = []
    for _ in range(ticks):
        got += c.run()
        if done():
            break
    return got


def test_offboard_loss_without_rc_returns_lands_and_disarms_then_shows_offboard(client: Client) -> None:
    offboard_hover(client)
    last_setpoint_s = client.vehicle.autopilot.commander.offboard_time_s
    run_until(client, lambda: "Failsafe activated\t" in texts(client), 250 * 3)  # the tab: an event's text
    assert 1.0 <= client.vehicle.sim.time_us * 1e-6 - last_setpoint_s <= 1.05  # COM_OF_LOSS_T
    assert events(client)[-1] == "Failsafe activated: Autopilot disengaged, switching to RTL"
    assert client.vehicle.mode is FlightMode.AUTO_RTL  # COM_OBL_RC_ACT 0 needs RC; NAV_RCL_ACT 2: Return
    assert heartbeat(client).system_status == M.MAV_STATE_CRITICAL
    run_until(client, lambda: not client.vehicle.armed, 250 * 30)
    assert not client.vehicle.armed and -client.vehicle.truth_local()[2] < 0.3  # landed where it was
    hb = heartbeat(client)
    assert mode_of(hb) is FlightMode.OFFBOARD and hb.system_status == M.MAV_STATE_STANDBY
    assert any(t.startswith("RTL: start return at") for t in texts(client))


def test_offboard_loss_with_hold_holds_and_flies_offboard_again_when_the_setpoints_return(client: Client) -> None:
    client.vehicle.params.set("COM_OBL_RC_ACT", 5)
    here = offboard_hover(client)
    run_until(client, lambda: "Failsafe activated\t" in texts(client), 250 * 3)
    assert events(client)[-1] == "Failsafe activated: Autopilot disengaged, switching to hold"
    assert client.vehicle.mode is FlightMode.AUTO_LOITER and client.vehicle.autopilot.commander.failsafe
    for _ in range(50):
        client.vehicle.autopilot.set_offboard(here)
        client.run()
    assert client.vehicle.mode is FlightMode.OFFBOARD
    assert heartbeat(client).system_status == M.MAV_STATE_ACTIVE


def test_the_end_of_a_mission_is_hold_and_said(client: Client) -> None:
    wp = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), LAT + 30, LON, 3.0)
    assert upload(client, [wp]).type == M.MAV_MISSION_ACCEPTED
    hover(client)
    assert set_mode(client, FlightMode.AUTO_MISSION) == M.MAV_RESULT_ACCEPTED
    run_until(client, lambda: client.vehicle.mode is not FlightMode.AUTO_MISSION, 250 * 30)
    assert client.vehicle.mode is FlightMode.AUTO_LOITER
    assert "Mission finished, loitering" in texts(client)


def test_return_near_home_does_not_climb_and_says_so(client: Client) -> None:
    hover(client, 2.5)
    assert command(client, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    top = 0.0
    for _ in range(250 * 20):
        client.run()
        top = max(top, -client.vehicle.truth_local()[2])
        if not client.vehicle.armed:
            break
    assert top < 2.9 and not client.vehicle.armed
    said = [t for t in texts(client) if t.startswith("RTL: start return at")]
    assert said and said[0].endswith("(3 m above destination)"), said


def test_return_from_far_climbs_to_rtl_return_alt(client: Client) -> None:
    hover(client, 2.5)
    client.vehicle.autopilot.commander.reposition((25.0, 0.0, -2.5))
    client.run(250 * 12)
    assert command(client, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    said = [t for t in texts(client) if t.startswith("RTL: start return at")]
    assert said[-1].endswith("(30 m above destination)"), said


def test_a_reposition_beyond_the_ceilings_is_accepted_and_not_flown(client: Client) -> None:
    """PX4 1.15 accepts DO_REPOSITION to any altitude (commander ACKs it); its navigator flies only a target inside
    the geofence and GF_MAX_HOR_DIST / GF_MAX_VER_DIST, which the shipped airframes set (500 m above home)."""
    hover(client)
    start = client.vehicle.truth_local()
    assert command(client, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, 1e9) == M.MAV_RESULT_ACCEPTED
    client.run(250 * 5)
    assert "Reposition is outside geofence" in texts(client)
    assert abs(client.vehicle.truth_local()[2] - start[2]) < 0.5 and client.vehicle.mode is FlightMode.AUTO_LOITER


def test_a_reposition_below_the_ground_ends_landed(client: Client) -> None:
    """No fence bounds a target below home (PX4 has none either): the vehicle comes down, lands and disarms."""
    hover(client)
    assert command(client, M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, -1e9) == M.MAV_RESULT_ACCEPTED
    client.run(250 * 20)
    assert not client.vehicle.armed and "Disarmed by landing\t" in texts(client)
