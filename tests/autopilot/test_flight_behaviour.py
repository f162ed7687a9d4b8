"""Flight behaviour PX4 users rely on: land detection in every mode, the commands a ground station sends,
failure injection and the failsafes it triggers, battery warnings. A real vehicle (JSBSim + the
autopilot) behind its MAVLink endpoint on in-memory links."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot import FlightMode
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from tests.autopilot.test_endpoint import Client
from tests.conformance.px4 import events

NAN = math.nan


@pytest.fixture
def client() -> Client:
    return Client().ready()


def command(c: Client, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    c.send(c.enc.command_long_encode(1, 1, cmd, 0, *p))
    for _ in range(50):
        for m in c.run():
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m.result
    raise AssertionError(f"no ACK for {cmd}")


def texts(c: Client) -> list[str]:
    return [m.text for m in c.inbox if m.get_type() == "STATUSTEXT"]


def hover(c: Client, alt: float = 5.0) -> None:
    c.vehicle.arm()
    c.vehicle.takeoff(alt)
    c.run(250 * 10)
    assert c.vehicle.truth_local()[2] < -alt + 0.3


def inject_in_hover(c: Client, unit: int, kind: int, instance: int = 0, alt: float = 5.0) -> np.ndarray:
    """SYS_FAILURE_EN on, hover, then MAV_CMD_INJECT_FAILURE (accepted); where it hovered (NED m)."""
    c.vehicle.params.set("SYS_FAILURE_EN", 1)
    hover(c, alt)
    start = np.asarray(c.vehicle.truth_local())
    assert command(c, M.MAV_CMD_INJECT_FAILURE, unit, kind, instance) == M.MAV_RESULT_ACCEPTED
    return start


def test_landing_in_offboard_is_detected_and_disarms_after_com_disarm_land(client: Client) -> None:
    hover(client)
    ap = client.vehicle.autopilot
    down = TrajectorySetpoint(position_ned_m=(NAN, NAN, NAN), velocity_ned_m_s=(0.0, 0.0, 0.7))
    for _ in range(25):
        ap.set_offboard(down)
        client.run()
    assert command(client, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED  # PX4 OFFBOARD
    states = []
    for _ in range(250 * 16):
        ap.set_offboard(down)
        states += [m.landed_state for m in client.run() if m.get_type() == "EXTENDED_SYS_STATE"]
        if not client.vehicle.armed:
            break
    assert not client.vehicle.armed, "still armed on the ground in OFFBOARD"
    assert client.vehicle.mode is FlightMode.OFFBOARD and ap.land_detector.landed
    assert M.MAV_LANDED_STATE_ON_GROUND in states[-3:]
    client.run(250)  # the rotors spin down
    assert client.vehicle.truth.rotor_rpm[0] < 100


def test_the_set_mode_message_changes_modes_as_do_set_mode(client: Client) -> None:
    hover(client)
    custom = (4 << 16) | (3 << 24)  # AUTO.LOITER
    client.send(client.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (5 << 24)))  # RTL
    ack = client.expect("COMMAND_ACK")
    assert ack.command == M.MAV_CMD_DO_SET_MODE and ack.result == M.MAV_RESULT_ACCEPTED
    assert client.vehicle.mode is FlightMode.AUTO_RTL
    client.send(client.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    assert client.vehicle.mode is FlightMode.AUTO_LOITER
    client.send(client.enc.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1 << 16))  # MANUAL: no RC
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_get_message_interval_reports_streamed_unstreamed_and_unknown(client: Client) -> None:
    def interval(msg_id: int) -> int:
        assert command(client, M.MAV_CMD_GET_MESSAGE_INTERVAL, msg_id) == M.MAV_RESULT_ACCEPTED
        return [m for m in client.inbox if m.get_type() == "MESSAGE_INTERVAL" and m.message_id == msg_id][
            -1
        ].interval_us

    assert interval(M.MAVLINK_MSG_ID_ATTITUDE) == 66_667  # PX4's 15 Hz on a GCS link (normal mode)
    assert interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION) == -1  # on request only
    assert interval(4242) == 0


def test_set_home_here_or_at_a_point_and_refused_when_absurd(client: Client) -> None:
    hover(client)
    assert command(client, M.MAV_CMD_DO_SET_HOME, 1) == M.MAV_RESULT_ACCEPTED
    here = client.vehicle.autopilot.commander.home
    assert here is not None and here[2] < -4.5
    assert command(client, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 12.0, 8.5, 480.0) == M.MAV_RESULT_DENIED
    assert any("more than 10 km" in t for t in texts(client))


def test_calibration_and_motor_test_only_while_disarmed(client: Client) -> None:
    assert command(client, M.MAV_CMD_PREFLIGHT_CALIBRATION, 1, 0, 0, 0, 0, 0, 0) == M.MAV_RESULT_ACCEPTED
    assert any("[cal] calibration done" in t for t in texts(client))
    assert command(client, M.MAV_CMD_DO_MOTOR_TEST, 2, M.MOTOR_TEST_THROTTLE_PERCENT, 30, 1.0) == (
        M.MAV_RESULT_ACCEPTED
    )
    client.run(100)
    rpm = client.vehicle.truth.rotor_rpm
    assert rpm[1] > 1000 and max(rpm[0], rpm[2], rpm[3]) < 1
    client.run(250 * 2)
    assert client.vehicle.truth.rotor_rpm[1] < 500  # stopped after its timeout
    assert command(client, M.MAV_CMD_DO_MOTOR_TEST, 7, 0, 30, 1.0) == M.MAV_RESULT_DENIED
    client.vehicle.arm()
    assert command(client, M.MAV_CMD_DO_MOTOR_TEST, 1, 0, 30, 1.0) == M.MAV_RESULT_DENIED
    assert command(client, M.MAV_CMD_PREFLIGHT_CALIBRATION, 1) == M.MAV_RESULT_DENIED


def test_reposition_with_int32_max_keeps_the_position_and_changes_the_altitude(client: Client) -> None:
    hover(client)
    start = np.asarray(client.vehicle.truth_local())
    home_alt = client.vehicle.truth.alt_m - 5.0
    client.send(client.enc.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, NAN,
                                              2**31 - 1, 2**31 - 1, home_alt + 8.0))  # fmt: skip
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    client.run(250 * 8)
    now = np.asarray(client.vehicle.truth_local())
    assert np.hypot(*(now - start)[:2]) < 0.5 and now[2] == pytest.approx(-8.0, abs=0.3)


def test_failure_injection_needs_sys_failure_en(client: Client) -> None:
    assert command(client, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF) == (
        M.MAV_RESULT_DENIED
    )
    client.vehicle.params.set("SYS_FAILURE_EN", 1)
    assert command(client, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_TYPE_OFF) == (
        M.MAV_RESULT_UNSUPPORTED
    )


def test_gps_off_in_flight_is_detected_and_the_vehicle_descends_level_instead_of_drifting_away(client: Client) -> None:
    start = inject_in_hover(client, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF)
    fixes = []
    for _ in range(250 * 40):
        fixes += [m.fix_type for m in client.run() if m.get_type() == "GPS_RAW_INT"]
        if not client.vehicle.armed:
            break
    assert events(client).count("Failsafe activated: Autopilot disengaged, switching to descend") == 1
    assert texts(client).count("Failsafe activated\t") == 1  # our own words go to the log only
    assert fixes[-1] == M.GPS_FIX_TYPE_NO_FIX
    assert not client.vehicle.armed, "it did not come down and disarm"
    drift = np.hypot(*(np.asarray(client.vehicle.truth_local()) - start)[:2])
    assert drift < 10.0, f"drifted {drift:.1f} m without GPS"  # 505 m in 60 s before


def test_a_gps_that_jumps_is_rejected_by_the_gate(client: Client) -> None:
    start = inject_in_hover(client, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_WRONG)
    client.run(250 * 3)
    assert np.hypot(*(np.asarray(client.vehicle.truth_local()) - start)[:2]) < 1.0  # not chasing 100 m
    assert client.vehicle.autopilot.estimator.position.gps_rejected > 10


def test_a_stuck_barometer_repeats_the_reading_it_stuck_at_until_cleared(client: Client) -> None:
    """PX4's FAILURE_TYPE_STUCK: the sensor goes on reporting, at its rate, the value it had when it stuck (it
    reported nothing at all when no other failure had been injected before it)."""
    ap = client.vehicle.autopilot

    def pressures(seconds: float) -> list[float]:
        seen = []
        for _ in range(round(250 * seconds)):
            client.run()
            if not seen or ap.last_baro.time_us != seen[-1][0]:
                seen.append((ap.last_baro.time_us, ap.last_baro.pressure_pa))
        return [p for _, p in seen[1:]]

    inject_in_hover(client, M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_STUCK)
    stuck = pressures(2.0)
    assert len(stuck) >= 95 and len(set(stuck)) == 1  # 50 Hz, one value
    assert command(client, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_OK) == (
        M.MAV_RESULT_ACCEPTED
    )
    live = pressures(1.0)
    assert len(set(live)) > 40  # the noise is back
    assert command(client, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_STUCK) == (
        M.MAV_RESULT_ACCEPTED
    )
    again = pressures(1.0)
    assert len(set(again)) == 1 and again[0] != stuck[0]  # stuck anew, at the reading of now


def test_a_motor_off_ends_in_a_detected_failure_not_in_nan(client: Client) -> None:
    inject_in_hover(client, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 1, alt=8.0)
    for _ in range(250 * 6):
        client.run()
    assert not client.vehicle.armed
    assert any("Critical failure detected" in t for t in texts(client)), texts(client)
    assert all(math.isfinite(x) for x in client.vehicle.truth_local())


def test_battery_low_critical_and_emergency_are_announced_and_critical_lands(client: Client) -> None:
    client.vehicle.params.set("COM_LOW_BAT_ACT", 2)
    hover(client)
    battery = client.vehicle.sim.battery
    said = ("Low battery level, return advised", "critical battery level: switching to land")  # PX4's events
    for remaining, expect in zip((0.14, 0.06), said, strict=True):
        battery.consumed_mah = battery.capacity_mah * (1.0 - remaining)
        client.run(250 * 2)
        assert events(client).count(expect) == 1, events(client)
    assert client.vehicle.mode is FlightMode.AUTO_LAND
    client.run(250 * 2)
    assert [e for e in events(client) if e in said] == list(said)  # each said once
    assert texts(client).count("Failsafe activated\t") == 2


def test_data_link_loss_in_the_air_triggers_nav_dll_act_and_its_return_is_said(client: Client) -> None:
    client.vehicle.params.set("NAV_DLL_ACT", 2)
    client.vehicle.params.set("COM_DL_LOSS_T", 5.0)
    hover(client)  # no ground station yet: nothing to lose
    assert client.vehicle.mode is not FlightMode.AUTO_RTL
    client.send(client.enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    for _ in range(250 * 3):  # then it falls silent
        client.run()
    assert client.vehicle.mode is not FlightMode.AUTO_RTL
    client.run(250 * 3)
    assert client.vehicle.mode is FlightMode.AUTO_RTL
    assert sum("Connection to ground station lost" in t for t in texts(client)) == 1
    assert events(client).count("GCS connection loss: switching to RTL") == 1
    client.send(client.enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
    client.run(5)
    assert any("Data link regained" in t for t in texts(client))


def test_reboot_keeps_the_parameters_restarts_the_rest_and_applies_the_control_rate() -> None:
    from mavfleet.autopilot.mavlink import MemoryLink
    from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle
    from mavfleet.sitl.vehicle import SimVehicle

    sim = SimVehicle("quad_x", seed=3, trace=False)
    link, peer = MemoryLink.pair("vehicle", "gcs")
    mv = MavlinkVehicle(sim, 1, [link], strict_handlers=True)
    enc, parser = M.MAVLink(None, srcSystem=255, srcComponent=190), M.MAVLink(None)

    def run(ticks: int) -> list:
        out = []
        for _ in range(ticks):
            mv.tick()
            for data in peer.receive():
                out += parser.parse_buffer(data) or []
        return out

    def cmd(*params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        peer.send(enc.command_long_encode(1, 1, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, *p).pack(enc))
        acks = [m for m in run(5) if m.get_type() == "COMMAND_ACK"]
        return acks[0].result

    sim.wait_ready()
    sim.params.set("MPC_XY_CRUISE", 7.0)
    sim.params.set("IMU_GYRO_RATEMAX", 200)  # read at boot only
    sim.arm()
    assert cmd(1) == M.MAV_RESULT_DENIED  # armed
    sim.disarm()
    assert cmd(2) == M.MAV_RESULT_UNSUPPORTED  # shutdown: no power switch here
    old = sim.autopilot
    assert cmd(1) == M.MAV_RESULT_ACCEPTED
    run(2)
    assert sim.autopilot is not old and mv.endpoint.autopilot is sim.autopilot
    t0 = sim.sim.time_us
    run(10)
    assert sim.sim.time_us - t0 == 10 * 5000  # 200 Hz control ticks now
    assert sim.params["MPC_XY_CRUISE"] == 7.0
    sim.wait_ready()  # a fresh estimator converges again
    sim.arm()
    sim.takeoff(3.0)
    sim.run(8)
    assert sim.truth_local()[2] < -2.7
    assert any(m.get_type() == "HEARTBEAT" for m in run(300))
