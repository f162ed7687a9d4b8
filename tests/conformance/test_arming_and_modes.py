"""Arming, disarming and mode changes answered as PX4 v1.15 answers them, frame by frame.

After PX4's src/modules/commander: Commander.cpp (arm, disarm and handle_command: a refusal is
TEMPORARILY_REJECTED; "Armed by external command"; printRejectMode's "Switching to <mode> is currently not
available", said for DO_SET_MODE only to component 190), UserModeIntention.cpp (any mode accepted while
disarmed; the mode after disarming), ModeUtil/mode_requirements.cpp (mode_req_prevent_arming) and
HealthAndArmingChecks/checks/modeCheck.cpp ("No offboard signal", "Mode not suitable for arming").
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.modes import FlightMode
from tests.autopilot.test_endpoint import Client
from tests.conformance.px4 import arm, command, heartbeat, hover, mode_of, set_mode, texts

DENIED_ARM = "Arming denied: Resolve system health failures first"


@pytest.fixture
def client() -> Client:
    return Client().ready()


@pytest.mark.parametrize(("mode", "why"), [(FlightMode.AUTO_LAND, "Mode not suitable for arming"),
                                           (FlightMode.AUTO_RTL, "Mode not suitable for arming"),
                                           (FlightMode.OFFBOARD, "No offboard signal"),
                                           (FlightMode.POSCTL, "No manual control input"),
                                           (FlightMode.AUTO_MISSION, "No valid mission available")])  # fmt: skip
def test_a_mode_is_selectable_on_the_ground_but_arming_in_it_is_refused_with_the_check_that_failed(
    client: Client, mode: FlightMode, why: str
) -> None:
    assert set_mode(client, mode) == M.MAV_RESULT_ACCEPTED  # PX4 accepts any mode while disarmed
    assert mode_of(heartbeat(client)) is mode
    assert arm(client) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert arm(client, force=True) == M.MAV_RESULT_TEMPORARILY_REJECTED  # from MAVLink the checks always run
    said = texts(client)
    assert f"Preflight Fail: {why}" in said and DENIED_ARM in said
    assert not client.vehicle.armed


def test_arming_and_disarming_say_who_did_it_and_leave_the_mode_alone(client: Client) -> None:
    assert arm(client) == M.MAV_RESULT_ACCEPTED
    hb = heartbeat(client)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and mode_of(hb) is FlightMode.AUTO_LOITER
    assert command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    # with the tab PX4 ends a text with that it also sends as an event (Commander.cpp: "Armed by %s\t")
    assert texts(client)[-2:] == ["Armed by external command\t", "Disarmed by external command\t"]


def test_disarming_in_the_air_is_temporarily_rejected(client: Client) -> None:
    hover(client)
    assert command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(client)[-1] == "Disarming denied: not landed" and client.vehicle.armed


@pytest.mark.parametrize("mode", [FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL, FlightMode.STABILIZED,
                                  FlightMode.OFFBOARD, FlightMode.AUTO_MISSION])  # fmt: skip
def test_in_the_air_a_mode_that_cannot_run_is_temporarily_rejected_in_px4_words(client: Client, mode) -> None:
    hover(client)
    assert set_mode(client, mode) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(client)[-1] == f"Switching to {mode.px4_name} is currently not available"
    assert client.vehicle.mode is FlightMode.AUTO_LOITER


def test_a_refused_switch_is_explained_to_a_ground_station_only(client: Client) -> None:
    hover(client)
    before = len(texts(client))
    assert set_mode(client, FlightMode.POSCTL, component=191) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert texts(client)[before:] == []


def test_land_mode_landing_ends_disarmed_in_hold_with_px4s_texts(client: Client) -> None:
    hover(client)
    assert command(client, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    client.run(250 * 12)
    assert not client.vehicle.armed
    assert mode_of(heartbeat(client)) is FlightMode.AUTO_LOITER  # UserModeIntention::onDisarm
    said = texts(client)
    assert said.index("Landing detected\t") < said.index("Disarmed by landing\t")  # events: PX4's tab
    assert "Takeoff detected\t" in said and "Landing at current position" in said


def test_a_default_takeoff_says_its_altitude(client: Client) -> None:
    assert arm(client) == M.MAV_RESULT_ACCEPTED
    assert command(client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                   float("nan")) == M.MAV_RESULT_ACCEPTED  # fmt: skip
    assert "Using default takeoff altitude: 2.5 m" in texts(client)


def test_takeoff_while_disarmed_selects_takeoff_and_arming_then_climbs(client: Client) -> None:
    nan = float("nan")
    assert command(client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == M.MAV_RESULT_ACCEPTED
    assert mode_of(heartbeat(client)) is FlightMode.AUTO_TAKEOFF and not client.vehicle.armed
    assert arm(client) == M.MAV_RESULT_ACCEPTED
    client.run(250 * 12)
    assert client.vehicle.mode is FlightMode.AUTO_LOITER and client.vehicle.truth_local()[2] < -2.2


def test_sys_status_says_rc_is_missing_and_whether_the_vehicle_can_arm_now(client: Client) -> None:
    """PX4's SYS_STATUS: RC_RECEIVER present and enabled but not healthy without manual control; the PREARM_CHECK
    health bit follows the arming checks of the mode selected."""
    rc, prearm = M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER, M.MAV_SYS_STATUS_PREARM_CHECK
    status = client.expect("SYS_STATUS", ticks=300)
    assert status.onboard_control_sensors_present & rc and status.onboard_control_sensors_enabled & rc
    assert not status.onboard_control_sensors_health & rc
    assert status.onboard_control_sensors_health & prearm
    assert set_mode(client, FlightMode.AUTO_LAND) == M.MAV_RESULT_ACCEPTED
    client.inbox.clear()
    assert not client.expect("SYS_STATUS", ticks=300).onboard_control_sensors_health & prearm


def test_takeoff_spools_up_ramps_the_thrust_from_zero_and_holds_at_the_takeoff_altitude(client: Client) -> None:
    """PX4's smooth takeoff (mc_pos_control/Takeoff/Takeoff.cpp): the rotors idle for COM_SPOOLUP_TIME after
    arming, then the climb-speed limit ramps over MPC_TKO_RAMP_T from a no-thrust start, so the climb starts
    seconds after the command (PX4 v1.15 SITL: about 4 s) and Hold follows later (about 8 s for 2.5 m); Hold
    keeps the takeoff's altitude (navigator/takeoff.cpp)."""
    from mavfleet.autopilot.control.takeoff import TakeoffState

    nan = float("nan")
    ap = client.vehicle.autopilot
    idle = ap.params["MOT_SPIN_IDLE"]
    assert arm(client) == M.MAV_RESULT_ACCEPTED
    armed_us = client.vehicle.sim.time_us
    assert command(client, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan) == M.MAV_RESULT_ACCEPTED
    states, lift_s, hold_s, commands = [], None, None, []
    for _ in range(250 * 12):
        client.run()
        t = (client.vehicle.sim.time_us - armed_us) / 1e6
        states.append((t, ap.takeoff.state))
        commands.append((t, max(ap.status.commands), ap.status.thrust))
        if lift_s is None and client.vehicle.truth_local()[2] < -0.1:
            lift_s = t
        if hold_s is None and client.vehicle.mode is FlightMode.AUTO_LOITER:
            hold_s = t
    spooled = next(t for t, s in states if s is not TakeoffState.SPOOLUP and s is not TakeoffState.DISARMED)
    assert abs(spooled - ap.params["COM_SPOOLUP_TIME"]) < 0.05
    assert all(c == idle for t, c, _ in commands if t < spooled)  # idle through the spool-up
    ramp = [thrust for t, _, thrust in commands if spooled < t < spooled + 0.5]
    assert ramp and max(ramp) < 0.5 * ap.hover_thrust.hover_thrust  # rising from zero, not a step to hover
    assert sum(ramp[-25:]) > sum(ramp[:25])
    assert lift_s is not None and hold_s is not None
    assert 2.5 < lift_s < 5.0 and 5.0 < hold_s < 10.0, (lift_s, hold_s)
    assert states[-1][1] is TakeoffState.FLIGHT and abs(client.vehicle.truth_local()[2] + 2.5) < 0.1
