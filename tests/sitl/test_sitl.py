"""The simulated world on its own: airframe files, rotor physics, ground, sensors, bad input."""

from __future__ import annotations

import logging
import math
import shutil
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from mavfleet.autopilot.hal import pressure_altitude_m
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.sitl import AirframeError, NoiseConfig, QuadrotorSim, SimulationDiverged, WindConfig, load_airframe
from mavfleet.sitl.airframe import airframes_root, available_airframes
from mavfleet.sitl.units import LBF_TO_N


def test_shipped_airframes_load_in_si() -> None:
    assert {"quad_x", "quad_250"} <= set(available_airframes())
    x, small = load_airframe("quad_x"), load_airframe("quad_250")
    assert x.mass_kg == pytest.approx(1.4) and small.mass_kg == pytest.approx(0.5)
    assert len(x.rotors) == 4 and x.gear_depth_m == pytest.approx(0.10)
    front_right = x.rotors[0]
    assert front_right.position_m[0] > 0 and front_right.position_m[1] > 0  # body FRD
    assert front_right.spin == -1  # PX4 quad X: motor 1 counter-clockwise
    assert 2.0 < x.max_thrust_n / (x.mass_kg * 9.80665) < 3.5
    assert small.rotors[0].k_n_per_rpm2 != x.rotors[0].k_n_per_rpm2


def test_rotor_force_follows_paper_model_k_rpm2() -> None:
    """JSBSim applies F = k*rpm^2 with k = MassLift*g/RPMLift^2, after the motor lag."""
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero())
    rotor = sim.airframe.rotors[0]
    cmd = 0.4
    sim.step([cmd] * 4, rotor.tau_s)
    rpm_after_tau = sim.truth().rotor_rpm[0]
    assert rpm_after_tau == pytest.approx(rotor.rpm_max * cmd * (1 - math.exp(-1.0)), rel=0.03)
    sim.step([cmd] * 4, 0.2)
    rpm = sim.truth().rotor_rpm[0]
    assert rpm == pytest.approx(cmd * rotor.rpm_max, rel=1e-3)
    k = rotor.mass_lift_kg * 9.80665 / rotor.rpm_lift**2
    # the force JSBSim applies: the four rotors' thrusts along -z body, nothing else pushing
    applied_n = -sim.fdm["forces/fbz-external-lbs"] * LBF_TO_N
    assert applied_n == pytest.approx(4 * k * rpm**2, rel=1e-6)
    assert sim.fdm["rotors/rotor-1/thrust-lbs"] * LBF_TO_N == pytest.approx(k * rpm**2, rel=1e-6)


def test_truth_fields_are_what_jsbsim_reports() -> None:
    """Each TruthState field holds its own quantity, read by name here (the sim reads them in bulk)."""
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero(), start_yaw_rad=0.4)
    sim.step([0.85, 0.8, 0.83, 0.81], 0.3)  # off the ground, rolling, pitching and yawing
    sim.step_n([0.85, 0.8, 0.83, 0.81], 1)  # over one physics step the IMU's averages are the values now
    t, f = sim.truth(), sim.fdm
    assert not t.on_ground and f["position/h-agl-ft"] > 0.5
    assert (t.lat_deg, t.lon_deg, t.alt_m) == (f["position/lat-geod-deg"], f["position/long-gc-deg"],
                                               f["position/h-sl-meters"])  # fmt: skip
    assert t.position_ned_m == sim.plane.to_ned(t.lat_deg, t.lon_deg, t.alt_m)
    assert t.position_ned_m[2] < -0.1
    ft = 0.3048
    assert t.velocity_ned_m_s == tuple(f[f"velocities/v-{a}-fps"] * ft for a in ("north", "east", "down"))
    assert t.euler_rad == (f["attitude/phi-rad"], f["attitude/theta-rad"], f["attitude/psi-rad"])
    assert t.rates_frd_rad_s == tuple(f[f"velocities/{a}-rad_sec"] for a in "pqr")
    assert t.accel_frd_m_s2 == tuple(f[f"accelerations/a-pilot-{a}-ft_sec2"] * ft for a in "xyz")
    assert t.rotor_rpm == tuple(f[f"rotors/rotor-{i}/rpm"] for i in range(1, 5))
    assert len(set(t.rotor_rpm)) == 4 and min(abs(x) for x in t.euler_rad + t.rates_frd_rad_s) > 0


def test_reaction_torque_yaws_the_body() -> None:
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero())
    hover = sim.airframe.hover_command
    # counter-clockwise rotors 1 and 2 faster: reaction torque turns the body clockwise (+yaw)
    for _ in range(400):
        sim.step([hover * 1.05, hover * 1.05, hover, hover], 0.004)
    t = sim.truth()
    assert not t.on_ground
    assert t.rates_frd_rad_s[2] > 0.1


def test_rests_on_ground_without_bounce_slide_or_sink(airframe: str) -> None:
    sim = QuadrotorSim(airframe, noise=NoiseConfig.zero())
    zs, xs = [], []
    for _ in range(500):
        t = sim.step([0.0] * 4, 0.004)
        zs.append(t.position_ned_m[2])
        xs.append(math.hypot(*t.position_ned_m[:2]))
    assert t.on_ground
    assert max(zs) - min(zs) < 1e-3  # no bounce
    assert max(xs) < 1e-3  # no slide
    assert abs(zs[-1]) < 0.005  # no sink (static leg deflection is ~1.5 mm)


def test_lift_off_is_clean_and_soft_touchdown_ends_at_rest() -> None:
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero())
    hover = sim.airframe.hover_command
    for _ in range(250):
        t = sim.step([hover * 1.08] * 4, 0.004)
    assert not t.on_ground and t.velocity_ned_m_s[2] < -0.5 and t.tilt_rad < 1e-3
    # descend at ~1 m/s onto the ground
    while t.position_ned_m[2] < -0.05 or not t.on_ground:
        vz = t.velocity_ned_m_s[2]
        cmd = hover * (1.0 + 0.3 * (vz - 1.0))
        t = sim.step([max(0.0, min(1.0, cmd))] * 4, 0.004)
    for _ in range(250):
        t = sim.step([0.0] * 4, 0.004)
    assert t.on_ground and t.speed_m_s < 0.01 and abs(t.position_ned_m[2]) < 0.005


def test_nan_and_out_of_range_rotor_commands_are_clamped_counted_reported(caplog) -> None:
    sim = QuadrotorSim("quad_x")
    with caplog.at_level(logging.WARNING, logger="mavfleet.sitl.quadrotor"):
        t = sim.step([math.nan, 1.7, -0.3, 0.5], 0.004)
    assert sim.stats.rotor_commands_clamped == 3
    assert "outside [0, 1] clamped" in caplog.text
    assert math.isfinite(t.position_ned_m[2])
    assert sim.fdm["rotors/rotor-1/cmd-norm"] == 0.0 and sim.fdm["rotors/rotor-2/cmd-norm"] == 1.0
    sim.step([0.5, math.nan, 0.4, 0.6], 0.004)  # a NaN between valid commands, which min and max pass over
    assert sim.stats.rotor_commands_clamped == 4
    assert [sim.fdm[f"rotors/rotor-{i}/cmd-norm"] for i in range(1, 5)] == [0.5, 0.0, 0.4, 0.6]


def test_non_finite_state_stops_with_time_and_quantity() -> None:
    sim = QuadrotorSim("quad_x")
    sim.step([0.5] * 4, 0.1)
    sim.fdm["rotors/rotor-1/rpm-max"] = math.nan  # corrupt the rotor model mid-run
    with pytest.raises(SimulationDiverged, match=r"t=0\.10[0-9] s: .*(velocity|acceleration|roll|pitch)"):
        sim.step([0.5] * 4, 0.004)
    with pytest.raises(SimulationDiverged):
        sim.step([0.5] * 4, 0.004)


def test_dt_must_be_whole_physics_periods() -> None:
    sim = QuadrotorSim("quad_x", physics_rate_hz=1000)
    with pytest.raises(ValueError, match="whole number of physics periods"):
        sim.step([0.0] * 4, 0.0015)


def test_sensor_rate_must_divide_physics_rate() -> None:
    with pytest.raises(ValueError, match="multiple of sensor_rate_hz"):
        QuadrotorSim("quad_x", physics_rate_hz=1000, sensor_rate_hz=300)


def _copy_airframe(tmp_path: Path) -> Path:
    folder = tmp_path / "quad_x"
    shutil.copytree(airframes_root() / "quad_x", folder)
    return folder


def test_missing_airframe_file_is_named(tmp_path: Path) -> None:
    folder = _copy_airframe(tmp_path)
    (folder / "rotors.xml").unlink()
    with pytest.raises(AirframeError, match=r"rotors\.xml: file not found"):
        load_airframe(folder)


def _drop_emptywt(text: str) -> str:
    return text.replace(text[text.index("<emptywt") : text.index("</emptywt>") + 10], "")


@pytest.mark.parametrize(
    ("file", "edit", "message"),
    [
        ("quad_x.xml", lambda t: t.replace("</mass_balance>", ""), r"quad_x\.xml: malformed XML"),
        ("quad_x.xml", _drop_emptywt, r"<mass_balance> has no <emptywt>"),
        (
            "rotors.xml",
            lambda t: t.replace('value="1">rotors/rotor-3/spin', 'value="2">rotors/rotor-3/spin'),
            r"rotors/rotor-3/spin must be 1 or -1, got 2",
        ),
        (
            "rotors.xml",
            lambda t: t.replace('value="0.02">rotors/rotor-2/tau-s', 'value="0.03">rotors/rotor-2/tau-s'),
            r"lag filter rotors/rotor-2/rpm has c1 50.0, which must be 1 / tau-s = 33.33",
        ),
        (
            "rotors.xml",
            lambda t: t.replace('value="5600">rotors/rotor-2/rpm-lift', 'value="5000">rotors/rotor-2/rpm-lift'),
            r"the thrust \(lbf\) of rotor-2 is 2.46051[0-9]+e-08 \* rpm\^2, which must be 3.08647[0-9]+e-08",
        ),
        (
            "rotors.xml",
            lambda t: t.replace('value="1">rotors/rotor-3/spin', 'value="-1">rotors/rotor-3/spin'),
            r"the reaction torque \(lbf ft\) of rotor-3 is -1.27003[0-9]+e-09 \* rpm\^2, which must be 1.27003",
        ),
        (
            "quad_x.xml",
            lambda t: t.replace(
                '<force name="disturbance" frame="LOCAL">', '<force name="disturbance-north" frame="LOCAL">'
            ),
            r"needs one <force name='disturbance' frame='LOCAL'>",
        ),
    ],
    ids=[
        "malformed-xml",
        "missing-element",
        "bad-rotor-value",
        "motor-lag-not-tau",
        "thrust-not-table",
        "torque-not-table",
        "old-disturbance-forces",
    ],
)
def test_bad_airframe_file_names_file_and_element(tmp_path: Path, file: str, edit, message: str) -> None:
    folder = _copy_airframe(tmp_path)
    path = folder / file
    path.write_text(edit(path.read_text()))
    with pytest.raises(AirframeError, match=message):
        load_airframe(folder)


def test_unknown_airframe_lists_the_shipped_ones() -> None:
    with pytest.raises(AirframeError, match="quad_250"):
        load_airframe("no_such_frame")


def test_zero_noise_sensors_read_truth() -> None:
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero())
    frame = sim.sensors()
    while frame.baro is None:  # the barometer runs at 50 Hz from its own phase
        sim.step([0.0] * 4, 0.004)
        frame = sim.sensors()
    t = sim.truth()
    assert frame.imu.gyro_rad_s == t.rates_frd_rad_s
    assert frame.imu.accel_m_s2 == t.accel_frd_m_s2
    assert frame.imu.accel_m_s2[2] == pytest.approx(-9.8, abs=0.05)  # specific force at rest
    assert pressure_altitude_m(frame.baro.pressure_pa) == pytest.approx(t.alt_m, abs=1e-6)


def test_gps_rate_and_latency() -> None:
    noise = NoiseConfig(gps_rate_hz=10.0, gps_latency_s=0.1)
    sim = QuadrotorSim("quad_x", noise=noise)
    deliveries = []
    for _ in range(3 * 250):
        frame = sim.sensors()
        if frame.gps is not None:
            deliveries.append((sim.time_us, frame.gps.time_us))
        sim.step([0.0] * 4, 0.004)
    valid = [v for _, v in deliveries]
    assert {b - a for a, b in pairwise(valid)} == {100_000}  # 10 Hz
    assert len(deliveries) >= 28
    assert all(delivered - v == 100_000 for delivered, v in deliveries)  # 100 ms latency


def test_noise_is_seeded() -> None:
    def gyro(seed: int) -> list[tuple[float, float, float]]:
        sim = QuadrotorSim("quad_x", seed=seed)
        out = []
        for _ in range(20):
            out.append(sim.sensors().imu.gyro_rad_s)
            sim.step([0.0] * 4, 0.004)
        return out

    assert gyro(1) == gyro(1)
    assert gyro(1) != gyro(2)


def test_noise_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="noise.gps_noise_h_m must be a finite number >= 0, got -1"):
        NoiseConfig(gps_noise_h_m=-1)


def test_wind_pushes_a_free_vehicle_downwind() -> None:
    sim = QuadrotorSim("quad_x", noise=NoiseConfig.zero(), wind=WindConfig.steady(east_m_s=5.0))
    hover = sim.airframe.hover_command
    for _ in range(500):
        t = sim.step([hover * 1.02] * 4, 0.004)
    assert t.velocity_ned_m_s[1] > 0.5


def test_wind_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="wind.turbulence_m_s"):
        WindConfig(turbulence_m_s=-1.0)


def test_local_tangent_plane_round_trip() -> None:
    plane = LocalTangentPlane(GeodeticPoint(47.397742, 8.545594, 488.0))
    p = plane.to_geodetic(120.0, -340.0, -25.0)
    assert np.allclose(plane.to_ned(*p.astuple()), (120.0, -340.0, -25.0), atol=1e-6)


def test_home_parse_names_the_problem() -> None:
    assert GeodeticPoint.parse("47.1,8.5,400") == GeodeticPoint(47.1, 8.5, 400.0)
    with pytest.raises(ValueError, match="LAT,LON,ALT"):
        GeodeticPoint.parse("47.1,8.5")
    with pytest.raises(ValueError, match="lat_deg"):
        GeodeticPoint.parse("97,8.5,400")


def test_hover_draws_the_battery_as_momentum_theory_says() -> None:
    """F450 on 4S hovering: about 10 A; charge drawn is current x time; the voltage sags under load."""
    sim = QuadrotorSim(load_airframe("quad_x"), noise=NoiseConfig.zero())
    hover = sim.airframe.hover_command
    full_v = sim.battery.voltage_v
    for _ in range(20 * 250):  # 20 s, reading the sensors each control tick as the autopilot does
        sim.sensors()
        sim.step_n([hover] * 4, 4)
    sample = sim.sensors().battery or sim.battery.sample(sim.time_us)
    assert 7.0 < sample.current_a < 14.0
    assert sample.consumed_mah == pytest.approx(sample.current_a * 20.0 / 3.6, rel=0.05)
    assert sample.voltage_v < full_v
