"""Closed-loop flight in full physics with default sensor noise: the figures issue 2 asks for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import FlightMode, MissionItem, TrajectorySetpoint
from sitl import WindConfig
from tests.conftest import hovering, settling_time, window
from tools.demo import square
from tools.sim_vehicle import CommandRefused, SimVehicle


def test_takeoff_to_5m_overshoot_and_settling(airframe: str) -> None:
    v = SimVehicle(airframe, seed=3)
    v.wait_ready()
    v.arm()
    t0 = v.time_s
    v.takeoff(5.0)
    v.run(12.0)
    w = window(v, t0)
    alt = -w["pos"][:, 2]
    assert alt.max() < 5.0 * 1.10, f"overshoot to {alt.max():.3f} m"
    assert settling_time(w["t"], alt - 5.0, 0.1) - t0 < 6.0
    assert v.mode is FlightMode.AUTO_LOITER


def test_hover_30s_holds_position(airframe: str) -> None:
    v = hovering(airframe, seed=4)
    hold = v.autopilot.status.trajectory.position_ned_m
    t0 = v.time_s
    v.run(30.0)
    p = window(v, t0)["pos"]
    horizontal = np.hypot(p[:, 0] - hold[0], p[:, 1] - hold[1])
    assert horizontal.max() < 0.15, f"horizontal deviation {horizontal.max():.3f} m"
    assert np.abs(p[:, 2] - hold[2]).max() < 0.10


def test_5m_position_step(airframe: str) -> None:
    v = hovering(airframe, seed=5)
    start = v.truth_local()
    target = (start[0] + 5.0, start[1], -5.0)
    t0 = v.time_s
    v.set_position_ned(*target)
    for _ in range(10 * 50):  # offboard setpoints streamed at 50 Hz for 10 s
        v.set_position_ned(*target)
        v.run(0.02)
    w = window(v, t0)
    north = w["pos"][:, 0] - start[0]
    assert north.max() < 5.0 * 1.10, f"overshoot to {north.max():.3f} m"
    err = np.linalg.norm(w["pos"] - np.array(target), axis=1)
    assert settling_time(w["t"], err, 0.1) - t0 < 6.0
    assert np.degrees(w["tilt"].max()) <= v.params["MPC_TILTMAX_AIR"]


def test_tilt_limit_holds_when_it_binds() -> None:
    v = hovering("quad_x", seed=6, params={"MPC_TILTMAX_AIR": 15.0})
    t0 = v.time_s
    target = (30.0, 0.0, -5.0)
    for _ in range(8 * 50):
        v.set_position_ned(*target)
        v.run(0.02)
    tilt = np.degrees(window(v, t0)["tilt"])
    assert tilt.max() > 13.0, "the limit never bound: the test proves nothing"
    # the setpoint never exceeds the limit; the attitude loop's overshoot and the
    # attitude estimate's error (about 0.5 deg each in this manoeuvre) may add to it
    assert tilt.max() <= 15.0 + 1.0


def test_square_waypoints_reached_at_rest() -> None:
    v = hovering("quad_x", seed=7, settle_s=1.0)
    items = square(10.0, 5.0, hold_s=1.0)
    v.fly_mission(items)
    mission = v.autopilot.commander.mission_task
    speeds, errors = [], []

    def check() -> bool:
        while len(speeds) < len(mission.progress.reached):
            r = mission.progress.reached[len(speeds)]
            speeds.append(v.truth.speed_m_s)
            errors.append(math.dist(v.truth_local(), items[r.index].position_ned_m))
        return mission.progress.finished

    v.run_until(check, timeout_s=90.0)
    assert [r.index for r in mission.progress.reached] == [0, 1, 2, 3]
    assert max(speeds) < 0.1, speeds
    assert max(errors) < v.params["NAV_ACC_RAD"] + 0.1, errors


def test_landing_detects_touchdown_stops_motors_and_disarms(airframe: str) -> None:
    v = hovering(airframe, seed=8)
    land_point = v.truth_local()
    v.land()
    v.run_until(lambda: not v.armed, timeout_s=30.0)
    texts = [e.text for e in v.autopilot.drain_events()]
    assert "Landing detected" in texts and "Disarmed by landing" in texts
    v.run(1.0)
    assert max(v.truth.rotor_rpm) < 1.0, "motors still turning after disarm"
    assert v.truth.on_ground and v.truth.speed_m_s < 0.02
    p = v.truth_local()
    assert math.hypot(p[0] - land_point[0], p[1] - land_point[1]) < 0.3


def test_yaw_step_90deg() -> None:
    v = hovering("quad_x", seed=9)
    hold = v.truth_local()
    t0 = v.time_s
    target = math.radians(90.0)
    for _ in range(5 * 50):
        v.set_position_ned(hold[0], hold[1], -5.0, yaw_rad=target)
        v.run(0.02)
    w = window(v, t0)
    yaw_err = np.degrees(np.angle(np.exp(1j * (w["euler"][:, 2] - target))))
    assert settling_time(w["t"], yaw_err, 2.0) - t0 < 3.0
    assert np.abs(w["pos"][:, 2] + 5.0).max() < 0.1


def test_holds_position_in_5ms_wind_with_gusts() -> None:
    wind = WindConfig.steady(north_m_s=3.0, east_m_s=4.0, gusts_m_s=5.0)
    v = hovering("quad_x", seed=10, wind=wind, settle_s=5.0)
    hold = v.autopilot.status.trajectory.position_ned_m
    t0 = v.time_s
    v.run(30.0)
    p = window(v, t0)["pos"]
    dev = np.linalg.norm(p - np.array(hold), axis=1)
    assert dev.max() < 0.5, f"deviation {dev.max():.3f} m"
    assert np.degrees(window(v, t0)["tilt"]).mean() > 2.0, "no wind reached the vehicle"


def test_same_seed_same_trajectory_bit_for_bit() -> None:
    def fly(seed: int) -> np.ndarray:
        v = SimVehicle("quad_x", seed=seed, wind=WindConfig.steady(2.0, 0.0, gusts_m_s=3.0))
        v.wait_ready()
        v.arm()
        v.takeoff(3.0)
        v.run(6.0)
        return np.concatenate([np.asarray(v.trace.pos), np.asarray(v.trace.euler)], axis=1)

    a, b, c = fly(11), fly(11), fly(12)
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, c)


def test_arming_refused_with_reason_until_estimator_ready() -> None:
    v = SimVehicle("quad_x", seed=13)
    v.run(0.1)
    with pytest.raises(CommandRefused, match="not ready"):
        v.arm()
    v.wait_ready()
    v.arm()
    assert v.armed


def test_takeoff_refused_when_disarmed() -> None:
    v = SimVehicle("quad_x", seed=14)
    v.wait_ready()
    with pytest.raises(CommandRefused, match="not armed"):
        v.takeoff(5.0)


def test_ground_truth_estimator_is_selectable_and_reported() -> None:
    v = hovering("quad_x", seed=15, estimator="truth", settle_s=1.0)
    assert any("ground truth" in e.text for e in v.autopilot.drain_events())
    before = v.truth
    v.tick()  # the estimate used in this tick is the truth it started from
    assert v.estimate.position_ned_m == before.position_ned_m
    assert v.estimate.quaternion == before.quaternion


def test_rtl_returns_home_and_lands() -> None:
    v = hovering("quad_x", seed=16, settle_s=1.0, params={"RTL_RETURN_ALT": 8.0})
    for _ in range(4 * 50):
        v.set_position_ned(8.0, 6.0, -5.0)
        v.run(0.02)
    v.return_to_launch()
    v.run_until(lambda: not v.armed, timeout_s=60.0)
    p = v.truth_local()
    assert math.hypot(p[0], p[1]) < 0.3


def test_offboard_refused_without_setpoint_and_lost_setpoints_fail_safe() -> None:
    v = hovering("quad_x", seed=17, settle_s=1.0)
    reply = v.autopilot.commander.set_mode(FlightMode.OFFBOARD)
    assert not reply.ok and "setpoint" in reply.reason
    for _ in range(10):
        v.set_velocity_ned(1.0, 0.0, 0.0, down_m=-5.0)
        v.run(0.05)
    assert v.mode is FlightMode.OFFBOARD
    v.run(v.params["COM_OF_LOSS_T"] + 0.5)
    assert v.mode is FlightMode.AUTO_LOITER
    assert any("offboard setpoints lost" in e.text for e in v.autopilot.drain_events())
    v.run(v.params["COM_OF_LAND_T"] + 0.5)
    assert v.mode is FlightMode.AUTO_LAND
    assert any("landing" in e.text for e in v.autopilot.drain_events())


def test_offboard_needs_a_fresh_setpoint() -> None:
    v = hovering("quad_x", seed=18, settle_s=1.0)
    v.autopilot.commander.set_offboard_setpoint(TrajectorySetpoint.hold((0.0, 0.0, -5.0)))
    v.run(0.6)  # the last setpoint is 0.6 s old: slower than the 2 Hz a stream needs
    with pytest.raises(CommandRefused, match="2 Hz"):
        v.start_offboard()
    v.set_position_ned(0.0, 0.0, -5.0)
    assert v.mode is FlightMode.OFFBOARD


def test_mission_items_in_local_frame_validate() -> None:
    with pytest.raises(ValueError, match="hold_s"):
        MissionItem.waypoint(1.0, 2.0, -3.0, hold_s=-1.0)
