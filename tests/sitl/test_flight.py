"""Closed-loop flight in full physics with default sensor noise: the figures of mavfleet.sitl.flight_checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavfleet.autopilot import FlightMode, MissionItem, TrajectorySetpoint
from mavfleet.sitl import WindConfig
from mavfleet.sitl import flight_checks as fc
from mavfleet.sitl.flight_checks import hovering
from mavfleet.sitl.vehicle import CommandRefused, SimVehicle


def test_takeoff_to_5m_overshoot_and_settling(airframe: str) -> None:
    t = fc.takeoff(airframe)
    assert t.peak < 5.0 * 1.10, f"overshoot to {t.peak:.3f} m"
    # from the command: PX4's takeoff first idles COM_SPOOLUP_TIME and ramps MPC_TKO_RAMP_T (1 + 3 s)
    assert t.settle_s < 6.0 + 1.0 + 3.0


def test_hover_30s_holds_position(airframe: str) -> None:
    h = fc.hover(airframe)
    assert h.horizontal_m < 0.15 and h.vertical_m < 0.10, h


def test_5m_position_step(airframe: str) -> None:
    s = fc.position_step(airframe)
    assert s.peak < 5.0 * 1.10, f"overshoot to {s.peak:.3f} m"
    assert s.settle_s < 6.0
    assert s.max_tilt_deg <= s.tilt_limit_deg


def test_tilt_limit_holds_when_it_binds() -> None:
    s = fc.position_step("quad_x", seed=6, distance_m=30.0, params={"MPC_TILTMAX_AIR": 15.0})
    assert s.max_tilt_deg > 13.0, "the limit never bound: the test proves nothing"
    # the setpoint never exceeds the limit; the attitude loop's overshoot and the
    # attitude estimate's error (about 0.5 deg each in this manoeuvre) may add to it
    assert s.max_tilt_deg <= 15.0 + 1.0


def test_square_waypoints_reached_at_rest() -> None:
    m = fc.square_mission("quad_x")
    assert m.reached == [0, 1, 2, 3]
    assert max(m.speeds_m_s) < 0.1, m.speeds_m_s
    assert max(m.errors_m) < 0.4, m.errors_m


def test_landing_detects_touchdown_stops_motors_and_disarms(airframe: str) -> None:
    ld = fc.landing(airframe)
    assert ld.detected and ld.disarmed
    assert ld.rotor_rpm_after < 1.0, "motors still turning after disarm"
    assert ld.on_ground and ld.speed_after_m_s < 0.02
    assert ld.distance_m < 0.3


def test_yaw_step_90deg() -> None:
    y = fc.yaw_step("quad_x")
    assert y.settle_s < 3.0 and y.altitude_disturbance_m < 0.1, y


def test_holds_position_in_5ms_wind_with_gusts() -> None:
    h = fc.hover("quad_x", seed=10, wind=WindConfig.steady(north_m_s=3.0, east_m_s=4.0, gusts_m_s=5.0))
    assert h.horizontal_m < 0.5 and h.vertical_m < 0.5, h
    assert h.mean_tilt_deg > 2.0, "no wind reached the vehicle"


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


def test_takeoff_while_disarmed_selects_takeoff_mode_and_waits_for_arming() -> None:
    """As PX4: a takeoff asked while disarmed is a mode change (any is accepted on the ground)."""
    v = SimVehicle("quad_x", seed=14)
    v.wait_ready()
    v.takeoff(5.0)
    v.run(1.0)
    assert v.mode is FlightMode.AUTO_TAKEOFF and not v.armed and v.truth_local()[2] > -0.1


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
    assert not reply.ok and "No offboard signal" in reply.reason
    for _ in range(10):
        v.set_velocity_ned(1.0, 0.0, 0.0, down_m=-5.0)
        v.run(0.05)
    assert v.mode is FlightMode.OFFBOARD
    v.run(v.params["COM_OF_LOSS_T"] + 0.5)
    assert v.mode is FlightMode.AUTO_RTL  # no manual control: NAV_RCL_ACT's Return (PX4's checkModeFallback)
    assert any(e.text == "Failsafe activated" for e in v.autopilot.drain_events())
    v.run_until(lambda: not v.armed, timeout_s=60.0)
    assert v.mode is FlightMode.OFFBOARD  # the user's mode, once disarmed


def test_offboard_needs_a_fresh_setpoint() -> None:
    v = hovering("quad_x", seed=18, settle_s=1.0)
    v.autopilot.commander.set_offboard_setpoint(TrajectorySetpoint.hold((0.0, 0.0, -5.0)))
    v.run(0.6)  # the last setpoint is 0.6 s old: slower than the 2 Hz a stream needs
    with pytest.raises(CommandRefused, match="No offboard signal"):
        v.start_offboard()
    v.set_position_ned(0.0, 0.0, -5.0)
    assert v.mode is FlightMode.OFFBOARD


def test_mission_items_in_local_frame_validate() -> None:
    with pytest.raises(ValueError, match="hold_s"):
        MissionItem.waypoint(1.0, 2.0, -3.0, hold_s=-1.0)


# PX4's own defaults (src/modules/mc_rate_control/mc_rate_control_params.c), pasted in: PX4's units
PX4_STOCK_RATE_GAINS = {
    **{f"MC_{a}RATE_{k}": v for a in ("ROLL", "PITCH") for k, v in (("P", 0.15), ("I", 0.2), ("D", 0.003))},
    "MC_YAWRATE_P": 0.2,
    "MC_YAWRATE_I": 0.1,
}


@pytest.mark.parametrize(
    ("airframe", "mismatch"),
    [
        ("quad_x", {"mass_scale": 0.8}),
        ("quad_x", {"mass_scale": 1.2}),
        ("quad_x", {"motor_scale": (0.9, 1.0, 1.0, 1.0)}),
        ("quad_250", {"motor_scale": (1.0, 1.0, 0.9, 1.0)}),
        ("quad_x", {"params": PX4_STOCK_RATE_GAINS}),
    ],
)
def test_a_vehicle_unlike_its_parameters_still_flies_the_square_within_tolerance(airframe, mismatch) -> None:
    """The autopilot knows its frame only by parameters (MPC_THR_HOVER, CA_ROTOR*): the true mass is
    20 % off, or one motor gives 10 % less thrust than the others, or the rate gains are PX4's stock ones."""
    m = fc.square_mission(airframe, **mismatch)
    assert m.reached == [0, 1, 2, 3]
    assert max(m.speeds_m_s) < 0.1, m.speeds_m_s
    assert max(m.errors_m) < 0.4, m.errors_m
