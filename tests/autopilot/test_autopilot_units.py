"""Autopilot parts in isolation: parameters, mixer, trajectories, attitude math."""

from __future__ import annotations

import math

import pytest

from mavfleet.autopilot import Autopilot, ParameterError, ParameterStore
from mavfleet.autopilot.control.hover_thrust import HoverThrustEstimator
from mavfleet.autopilot.control.mixer import Mixer, normalised_allocation, rotors_from_params
from mavfleet.autopilot.estimator.attitude import AttitudeEstimator
from mavfleet.autopilot.mathutil import euler_from_quat, quat_from_body_z_yaw, quat_from_euler, rotate, yaw_from_quat
from mavfleet.autopilot.navigator import HoldTask
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from mavfleet.autopilot.trajectory import LineTrajectory
from mavfleet.sitl import load_airframe
from mavfleet.sitl.airframe import AirframeError, autopilot_defaults
from mavfleet.sitl.sensors import EARTH_FIELD_NED_GAUSS


def test_unknown_parameter_is_refused_with_suggestion() -> None:
    store = ParameterStore()
    with pytest.raises(ParameterError, match="unknown parameter 'MPC_XY_VELMAX'; did you mean MPC_XY_VEL_MAX"):
        store.set("MPC_XY_VELMAX", 3.0)


def test_out_of_range_parameter_is_refused_and_nothing_changes() -> None:
    store = ParameterStore()
    before = store["MPC_TILTMAX_AIR"]
    with pytest.raises(ParameterError, match=r"MPC_TILTMAX_AIR: value 120 outside allowed range \[5, 89\] deg"):
        store.set("MPC_TILTMAX_AIR", 120)
    with pytest.raises(ParameterError, match="outside allowed range"):
        store.set("MPC_TILTMAX_AIR", math.nan)
    assert store["MPC_TILTMAX_AIR"] == before


def test_integer_parameter_must_be_whole() -> None:
    with pytest.raises(ParameterError, match="must be an integer"):
        ParameterStore({"IMU_GYRO_RATEMAX": 250.5})


def test_every_parameter_starts_within_its_range_and_the_readme_counts_them() -> None:
    """The table a ground station downloads: each default is one the parameter accepts, and sitl/README.md's
    count of the parameters used and kept is the table's."""
    from pathlib import Path

    from mavfleet.autopilot.params import PARAMS

    for d in PARAMS:
        assert d.min <= d.default <= d.max and (not d.is_int or d.default == int(d.default)), d
        assert ParameterStore().set(d.name, d.default) == d.default
    used, kept = sum(d.acts for d in PARAMS), sum(not d.acts for d in PARAMS)
    readme = (Path(__file__).parents[2] / "sitl" / "README.md").read_text()
    assert f"{len(PARAMS)} parameters: the {used} the autopilot uses" in readme and f"and {kept} more" in readme


def test_the_airframe_sets_the_battery_parameters_of_its_pack() -> None:
    for name in ("quad_x", "quad_250"):
        frame = load_airframe(name)
        store = ParameterStore(airframe_defaults=autopilot_defaults(frame))
        assert store["BAT1_N_CELLS"] == frame.battery.cells and store["BAT1_CAPACITY"] == frame.battery.capacity_mah


def test_parameter_change_reaches_the_controllers() -> None:
    ap = Autopilot(ParameterStore(None, autopilot_defaults(load_airframe("quad_x"))))
    ap.params.set("MPC_XY_P", 1.5)
    assert ap.position_control.kp[0] == 1.5


def test_control_rate_must_divide_into_outer_rate() -> None:
    with pytest.raises(ParameterError, match="multiple of MPC_LOOP_HZ"):
        Autopilot(ParameterStore({"MPC_LOOP_HZ": 60}))


def test_physics_rate_must_be_multiple_of_control_rate() -> None:
    from mavfleet.sitl.vehicle import SimVehicle

    with pytest.raises(ValueError, match="must be a multiple of the control rate"):
        SimVehicle("quad_x", physics_rate_hz=1000, params={"IMU_GYRO_RATEMAX": 300, "MPC_LOOP_HZ": 50})


def _mixer(name: str) -> tuple[Mixer, ParameterStore]:
    params = ParameterStore(None, autopilot_defaults(load_airframe(name)))
    return Mixer(params), params


@pytest.mark.parametrize("name", ["quad_x", "quad_250"])
def test_mixer_hover_and_torque_signs(name: str) -> None:
    af = load_airframe(name)
    mixer, _ = _mixer(name)
    true_hover = af.mass_kg * 9.80665 / af.max_thrust_n  # normalised collective thrust
    hover = mixer.mix(true_hover, (0.0, 0.0, 0.0))
    assert all(c == pytest.approx(af.hover_command, rel=1e-3) for c in hover)  # THR_MDL_FAC = 1: u = sqrt(t)
    roll_right = mixer.mix(true_hover, (0.05, 0.0, 0.0))
    # positive roll torque (right wing down) needs the left rotors (2, 3) faster
    assert roll_right[1] > roll_right[0] and roll_right[2] > roll_right[3]
    yaw_right = mixer.mix(true_hover, (0.0, 0.0, 0.02))
    # positive yaw comes from the counter-clockwise rotors (1, 2)
    assert yaw_right[0] > yaw_right[2] and yaw_right[1] > yaw_right[3]


def test_allocation_is_normalised_as_px4_does_it() -> None:
    """ControlAllocationPseudoInverse: unit roll/pitch moves a quad X's motors by 1/sqrt(2), unit yaw and
    unit thrust by 1, whatever the frame's size (so PX4's normalised gains mean the same on every quad)."""
    for name in ("quad_x", "quad_250"):
        _, params = _mixer(name)
        mix = normalised_allocation(rotors_from_params(params))
        assert abs(mix[:, 0]).tolist() == pytest.approx([2**-0.5] * 4)
        assert abs(mix[:, 1]).tolist() == pytest.approx([2**-0.5] * 4)
        assert abs(mix[:, 2]).tolist() == pytest.approx([1.0] * 4)
        assert mix[:, 3].tolist() == pytest.approx([1.0] * 4)


def test_thrust_curve_follows_thr_mdl_fac() -> None:
    mixer, params = _mixer("quad_x")
    assert mixer.mix(0.25, (0.0, 0.0, 0.0)) == pytest.approx([0.5] * 4)  # thrust ~ u^2
    params.set("THR_MDL_FAC", 0.0)
    mixer.apply_params(params)
    assert mixer.mix(0.25, (0.0, 0.0, 0.0)) == pytest.approx([0.25] * 4)  # linear


def test_mixer_refuses_a_rotor_layout_without_roll_authority() -> None:
    params = ParameterStore()
    for i in range(4):
        params.set(f"CA_ROTOR{i}_PY", 0.0)
    with pytest.raises(ValueError, match="CA_ROTOR"):
        Mixer(params)


def test_mixer_keeps_roll_authority_at_full_thrust() -> None:
    mixer, _ = _mixer("quad_x")
    c = mixer.mix(1.0, (0.2, 0.0, 0.0))
    assert all(0.0 <= x <= 1.0 for x in c)
    assert c[1] > c[0]  # roll still commanded: thrust gave way
    assert sum(x * x for x in c) < 4.0 - 1e-6  # and the collective is below full: it gave way, not roll


def test_hover_thrust_estimator_learns_a_heavier_vehicle_and_gates_outliers() -> None:
    """PX4's zero-order EKF: a_up = g T / h - g. Hovering still at T = 0.5 means h = 0.5."""
    params = ParameterStore({"MPC_THR_HOVER": 0.4})
    hte = HoverThrustEstimator(params)
    for _ in range(1000):  # 20 s at 50 Hz, hovering at 0.5 with 0.3 m/s^2 of alternating noise
        hte.update(0.5, 0.3 if _ % 2 else -0.3, (0.0, 0.0, 0.0), 0.02)
    assert hte.estimate == pytest.approx(0.5, abs=0.01)
    hte.update(0.5, 40.0, (0.0, 0.0, 0.0), 0.02)  # a bump on landing: gated
    assert hte.estimate == pytest.approx(0.5, abs=0.01)
    hte.update(0.5, 0.0, (0.0, 0.0, 5.0), 0.02)  # too fast down to trust
    params.set("MPC_USE_HTE", 0)
    hte.apply_params(params)
    assert hte.hover_thrust == 0.4


def test_airframe_autopilot_file_errors_name_the_file_and_key(tmp_path) -> None:
    import shutil

    from mavfleet.sitl.airframe import airframes_root

    folder = tmp_path / "quad_x"
    shutil.copytree(airframes_root() / "quad_x", folder)
    (folder / "autopilot.toml").write_text("[params]\nMC_ROLLRATE_P = 9.0\n")
    with pytest.raises(AirframeError, match=r"autopilot.toml: params.MC_ROLLRATE_P: .*outside allowed range"):
        load_airframe(folder)
    (folder / "autopilot.toml").write_text("[params]\nMPC_THR_HOVR = 0.4\n")
    with pytest.raises(AirframeError, match="did you mean MPC_THR_HOVER"):
        load_airframe(folder)


@pytest.mark.parametrize("name", ["quad_x", "quad_250"])
def test_autopilot_rotor_layout_matches_the_frame_to_the_millimetre(name: str) -> None:
    af = load_airframe(name)
    rotors = rotors_from_params(ParameterStore(None, autopilot_defaults(af)))
    for rotor, spec in zip(rotors, af.rotors, strict=True):
        assert (rotor.x_m, rotor.y_m) == pytest.approx(spec.position_m[:2], abs=5e-4)
        assert math.copysign(1.0, rotor.km_m) == -spec.spin  # PX4: KM > 0 counter-clockwise


def test_trajectory_ends_at_rest_within_limits() -> None:
    traj = LineTrajectory((0.0, 0.0, -5.0), (20.0, 0.0, -5.0), 5.0, 3.0, 0.0)
    speeds, accs = [], []
    t = 0.0
    while t < traj.duration:
        _, v, a = traj.sample(t)
        speeds.append(math.hypot(*v))
        accs.append(math.hypot(*a))
        t += 0.01
    assert max(speeds) <= 5.0 + 1e-9 and max(accs) <= 3.0 + 1e-9
    p, v, a = traj.sample(traj.duration + 1.0)
    assert p == (20.0, 0.0, -5.0) and v == (0.0, 0.0, 0.0)


def test_body_z_yaw_attitude_round_trip() -> None:
    q = quat_from_euler(0.2, -0.1, 1.3)
    z_b = rotate(q, (0.0, 0.0, 1.0))
    roll, pitch, yaw = euler_from_quat(quat_from_body_z_yaw(z_b, 1.3))
    assert (roll, pitch, yaw) == pytest.approx((0.2, -0.1, 1.3), abs=1e-9)


def test_zero_length_trajectory_is_done_at_once() -> None:
    traj = LineTrajectory((1.0, 2.0, -5.0), (1.0, 2.0, -5.0), math.inf, math.inf, 3.0)
    assert traj.duration == 0.0 and traj.done(3.0)
    assert traj.sample(4.0) == ((1.0, 2.0, -5.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_magnetometer_pulls_a_wrong_heading_estimate_back() -> None:
    """Regression: the yaw correction had the wrong sign, so heading errors grew (a slow toilet bowl)."""
    field = EARTH_FIELD_NED_GAUSS
    est = AttitudeEstimator(declination_rad=math.atan2(field[1], field[0]))
    est.q, est.initialized = quat_from_euler(0.0, 0.0, math.radians(10.0)), True
    for _ in range(250 * 60):  # 60 s at rest, level, heading north
        est.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.80665), field, 0.004)
    assert abs(math.degrees(yaw_from_quat(est.q))) < 0.5


def test_the_rate_integrator_does_not_wind_up_toward_a_torque_the_mixer_cut() -> None:
    from mavfleet.autopilot.control.rate import RateController
    from mavfleet.autopilot.params import ParameterStore

    rc = RateController(ParameterStore())
    rc.update((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)  # demanding roll
    before = rc.integral[0]
    for _ in range(50):  # a roll rate it cannot reach, the mixer saturated: the integrator holds still
        rc.update((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004, saturated=(True, True, False))
    assert rc.integral[0] == before
    for _ in range(50):  # not saturated: it integrates
        rc.update((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    grown = rc.integral[0]
    assert grown > 0.1
    rc.update((-3.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004, saturated=(True, True, False))
    assert rc.integral[0] < grown  # unwinding, away from the saturation, is always allowed


def test_the_d_term_is_low_passed_at_mc_dterm_cutoff() -> None:
    from mavfleet.autopilot.control.rate import RateController
    from mavfleet.autopilot.params import ParameterStore

    p_only = -0.01  # MC_ROLLRATE_P's least value times the 1 rad/s step
    filtered = RateController(ParameterStore({"MC_ROLLRATE_P": 0.01, "MC_ROLLRATE_I": 0}))
    raw = RateController(ParameterStore({"MC_ROLLRATE_P": 0.01, "MC_ROLLRATE_I": 0, "MC_DTERM_CUTOFF": 0}))
    for rc in (filtered, raw):
        rc.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004)
    kick_f = filtered.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.004)[0] - p_only
    kick_r = raw.update((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.004)[0] - p_only
    a = 1 - math.exp(-2 * math.pi * 30.0 * 0.004)  # 30 Hz at 250 Hz
    assert kick_f == pytest.approx(a * kick_r, rel=1e-6) and abs(kick_f) < abs(kick_r)


def test_a_fleet_spreads_its_vehicles_outer_loops_over_the_control_ticks() -> None:
    """Vehicles stepped together in one worker must not all run their 50 Hz loop on the same tick."""
    from mavfleet.sitl.vehicle import SimVehicle

    ticks: dict[int, list[int]] = {}
    for phase in (0, 1, 2):
        v = SimVehicle("quad_x", seed=1, outer_loop_phase=phase, trace=False)
        seen = ticks[phase] = []
        outer = v.autopilot._outer_loop
        count = [0]

        def spy(est, outer=outer, seen=seen, count=count):
            seen.append(count[0])
            outer(est)

        v.autopilot._outer_loop = spy
        for count[0] in range(10):
            v.tick()
    assert ticks[0] == [0, 5] and ticks[1] == [4, 9] and ticks[2] == [3, 8]


def test_the_estimators_one_call_step_is_the_attitude_step_then_the_prediction_to_the_bit() -> None:
    """In flight the pipeline runs both filters' IMU steps in one compiled call (pipeline.imu_step); it must
    leave both filters, and the delayed-fusion history, exactly as their own steps called in turn do."""
    from mavfleet.autopilot.estimator import Estimator
    from mavfleet.autopilot.estimator.pipeline import imu_step

    a, b = Estimator(0.03), Estimator(0.03)
    for est in (a, b):
        est.attitude.initialized = True
        est.attitude.q = quat_from_euler(0.1, -0.05, 1.2)
        est.attitude.set_kinematic_acceleration((0.2, -0.1, 0.05))
        est.position.valid = True
        est.position.v[:] = (1.0, -0.5, 0.2)
        est.position.b[:] = (0.01, -0.02, 0.03)
    mag = (0.2, 0.05, 0.4)
    for k in range(60):  # past a gravity correction (every 20 ms) and the magnetometer's steps
        gyro, accel = (0.01 * k, -0.02, 0.005), (0.3, -0.2, -9.7 + 0.01 * k)
        m = mag if k % 5 == 0 else None
        a.attitude.update(gyro, accel, m, 0.004)
        a.position.predict(4000 * k, a.attitude.q, accel, 0.004)
        att = b.attitude
        att.q, att.rates = imu_step(att.q, att.rates, gyro, accel, m or (0.0, 0.0, 0.0), m is not None, 0.004,
                                    att.kinematic_acc_ned, 4000 * k, True, True, *b._imu_step_constants)  # fmt: skip
    assert (a.attitude.q, a.attitude.rates) == (b.attitude.q, b.attitude.rates)
    assert a.attitude.state.tolist() == b.attitude.state.tolist()
    assert a.position.state.tolist() == b.position.state.tolist()
    assert a.position.history.tolist() == b.position.history.tolist()
    assert a.position._state_at(4000 * 30) == [120000, *a.position.history[30, 1:].tolist()]


@pytest.mark.parametrize(("name", "value"), [("MC_ROLL_P", 9.0), ("MC_PITCHRATE_P", 0.25), ("CA_ROTOR0_KM", 0.08)])
def test_a_gain_set_in_flight_is_what_the_control_tick_flies_with_from_then_on(name, value) -> None:
    """The compiled control tick takes its gains and allocation as prepared arguments: a parameter set in the air
    must reach them, so the vehicle flies as one that had the value from the start."""
    from mavfleet.sitl.vehicle import SimVehicle

    set_late = SimVehicle("quad_x", seed=5, trace=False)
    from_start = SimVehicle("quad_x", seed=5, trace=False, params={name: value})
    set_late.params.set(name, value)
    for v in (set_late, from_start):
        v.wait_ready()
        v.arm()
        v.takeoff(3.0)
        v.run(6.0)
    assert set_late.truth == from_start.truth
    default = SimVehicle("quad_x", seed=5, trace=False)
    default.wait_ready()
    default.arm()
    default.takeoff(3.0)
    default.run(6.0)
    assert default.truth != set_late.truth  # the value changed the flight


@pytest.mark.parametrize(
    ("fields", "error"),
    [
        ({"position_ned_m": (1.0, math.inf, 0.0)}, "position_ned_m must be 3 components, each finite or NaN"),
        ({"velocity_ned_m_s": (1.0, 2.0)}, "velocity_ned_m_s must be 3 components"),
        ({"acceleration_ned_m_s2": (math.nan, -math.inf, 0.0)}, "acceleration_ned_m_s2 must be 3 components"),
        ({"position_ned_m": (math.nan, math.inf, 1.0)}, "position_ned_m must be"),
        ({"yaw_rad": math.inf}, "yaw_rad must be finite or NaN, got inf"),
        ({"yawspeed_rad_s": -math.inf}, "yawspeed_rad_s must be finite or NaN, got -inf"),
    ],
)
def test_trajectory_setpoint_refuses_infinities_and_wrong_lengths(fields, error) -> None:
    with pytest.raises(ValueError, match=error):
        TrajectorySetpoint(**fields)


def test_trajectory_setpoint_takes_nan_as_free_and_refuses_non_numbers() -> None:
    sp = TrajectorySetpoint((math.nan, 2.0, -5.0), (0.5, math.nan, 0.0), yaw_rad=math.nan, yawspeed_rad_s=0.1)
    assert sp.velocity_ned_m_s[0] == 0.5 and math.isnan(sp.position_ned_m[0])
    with pytest.raises(TypeError):
        TrajectorySetpoint((1.0, None, 0.0))  # type: ignore[arg-type]


def test_hold_task_holds_its_point_and_yaw() -> None:
    task = HoldTask((1.0, 2.0, -5.0), 0.3)
    sp = task.update(None, 0.0)  # type: ignore[arg-type]
    assert sp == TrajectorySetpoint((1.0, 2.0, -5.0), (0.0, 0.0, 0.0), yaw_rad=0.3)
    assert task.update(None, 9.0) == sp
