"""A scenario's simulated world: mismatch (airframe, mass_scale), weather (wind, turbulence), GPS walk and
disturbances, each measured on real JSBSim, in lockstep and for the live fleet, and bad values refused."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.sitl.disturbance import Disturbance
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.flight_checks import hovering
from mavfleet.sitl.sensors import GPS_PRESETS, NoiseConfig
from mavfleet.sitl.wind import WindConfig
from mavfleet.tools.scenario import Scenario, ScenarioError, bundled_scenarios, load_scenario, parse_scenario
from mavfleet.tools.sitl_cli import scenario_fleet
from tests.strict import lockstep_fleet, run_lockstep

SHORT = Path(__file__).parents[1] / "scenarios" / "short.toml"


def short_data() -> dict:
    return tomllib.loads(SHORT.read_text())


# -- bad input ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(disturbance=[{"vehicle": 7, "kind": "impulse", "start_s": 1.0,
                                          "impulse_ned_n_s": [0, 1, 0]}]), "vehicle = 7: no such vehicle"),
        (lambda d: d.update(disturbance=[{"vehicle": 1, "kind": "force", "start_s": 1.0, "duration_s": -2.0,
                                          "force_ned_n": [0, 1, 0]}]), "duration_s = -2.0: must be a number in"),
        (lambda d: d.update(disturbance=[{"vehicle": 1, "kind": "shove", "start_s": 1.0}]), "kind = 'shove'"),
        (lambda d: d.update(disturbance=[{"vehicle": 1, "kind": "impulse", "start_s": 1.0}]),
         "disturbance[0].impulse_ned_n_s: missing"),
        (lambda d: d.setdefault("sim", {}).update(gps="survey"), "sim.gps = 'survey': must be one of"),
        (lambda d: d["vehicle"][1].update(mass_scale=0), "vehicle 2: mass_scale = 0: must be a number in (0, 5]"),
        (lambda d: d["vehicle"][1].update(mass_scale=-1.5), "mass_scale = -1.5"),
        (lambda d: d.setdefault("sim", {}).update(turbulence_m_s=-1), "sim.turbulence_m_s = -1"),
        (lambda d: d["vehicle"][0].update(wind_ned_m_s=[1, 2]), "vehicle 1: wind_ned_m_s = (1, 2)"),
    ],
)  # fmt: skip
def test_bad_world_keys_are_refused_naming_key_and_value(edit, message: str) -> None:
    data = short_data()
    edit(data)
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        parse_scenario(data, "short.toml")


def test_every_gps_preset_of_the_simulator_can_be_named_by_a_scenario() -> None:
    for name in GPS_PRESETS:
        data = short_data()
        data["sim"] = {"gps": name}
        setup = parse_scenario(data, "short.toml").simulation.setup(1)
        assert setup.noise == NoiseConfig.with_gps(name)


# -- each kind, measured on the vehicle ------------------------------------------------------------------
def test_an_impulse_gives_the_velocity_step_of_momentum_and_is_timed_from_arming() -> None:
    kick = Disturbance.impulse(14.0, (0.0, 3.0, 0.0))  # N s, east, 14 s after arming (in the hover)
    v = hovering("quad_x", seed=2, disturbances=[kick], settle_s=0.0, noise=NoiseConfig.zero())
    armed_s = v._armed_at_us * 1e-6
    v.run(armed_s + 13.0 - v.time_s)  # to 1 s before the kick
    east = []
    for _ in range(150):  # 3 s around the kick at 50 Hz
        v.run(0.02)
        east.append(v.truth.velocity_ned_m_s[1])
    mass = v.airframe.mass_kg
    assert max(east) == pytest.approx(3.0 / mass, rel=0.2)  # J = m dv, less what the loop already fought back
    assert abs(east[0]) < 0.1  # still before it


def test_a_force_pushes_for_its_duration_then_stops() -> None:
    push = Disturbance(14.0, 2.0, (2.0, 0.0, 0.0))  # 2 N north for 2 s, from 14 s after arming (in the hover)
    v = hovering("quad_x", seed=2, disturbances=[push], settle_s=0.0, noise=NoiseConfig.zero())
    start = v.truth_local()[0]
    forces = []
    for _ in range(600):
        v.run(0.02)
        forces.append(v.sim.disturbance_ned_n[0])
    assert max(forces) == 2.0 and forces[-1] == 0.0
    assert sum(1 for f in forces if f) == pytest.approx(100, abs=2)  # 2 s of 50 Hz samples
    assert abs(v.truth_local()[0] - start) < 0.2  # the position loop brought it back


def test_mass_scale_is_a_payload_the_autopilot_does_not_know_of() -> None:
    light, heavy = hovering("quad_x", seed=3), hovering("quad_x", seed=3, mass_scale=1.3)
    assert heavy.sim._fdm["inertia/mass-slugs"] / light.sim._fdm["inertia/mass-slugs"] == pytest.approx(1.3)
    assert heavy.params["MPC_THR_HOVER"] == light.params["MPC_THR_HOVER"]  # the autopilot knows no mass
    true_hover = 1.3 * heavy.airframe.mass_kg * 9.80665 / heavy.airframe.max_thrust_n
    assert heavy.autopilot.hover_thrust.estimate == pytest.approx(true_hover, abs=0.02)  # it learnt it
    assert heavy.autopilot.status.thrust / light.autopilot.status.thrust == pytest.approx(1.3, rel=0.05)


def test_wind_tilts_the_vehicle_into_it() -> None:
    still = hovering("quad_250", seed=4, settle_s=5.0)
    west_wind = hovering("quad_250", seed=4, wind=WindConfig((0.0, 4.0, 0.0)), settle_s=5.0)
    assert west_wind.truth.euler_rad[0] < math.radians(-3) < still.truth.euler_rad[0]  # leans west, into the wind
    assert abs(west_wind.truth_local()[1]) < 0.35  # and holds its place


def test_turbulence_moves_the_air_around_the_mean_wind() -> None:
    """JSBSim's Dryden model convects its gusts with the airspeed: at 4 m/s they come as slow swells."""

    def air_deviation(wind: WindConfig) -> float:
        v = hovering("quad_x", seed=4, wind=wind, settle_s=0.0)
        samples = []
        for _ in range(200):  # 20 s
            v.run(0.1)
            samples.append(np.subtract(v.sim.air_velocity_ned_m_s(), wind.mean_ned_m_s))
        return float(np.sqrt(np.mean(np.square(samples))))

    assert air_deviation(WindConfig((0.0, 4.0, 0.0))) < 1e-6
    assert air_deviation(WindConfig((0.0, 4.0, 0.0), 15.4)) > 0.3


@pytest.mark.parametrize(("preset", "low", "high"), [("rtk", 0.0, 0.05), ("standard", 0.3, 3.0)])
def test_a_gps_preset_adds_a_slow_walk_to_the_white_noise(preset: str, low: float, high: float) -> None:
    from mavfleet.sitl.quadrotor import QuadrotorSim

    sim = QuadrotorSim("quad_x", noise=NoiseConfig.with_gps(preset), seed=5)
    plane, errors = LocalTangentPlane(sim.home), []
    for _ in range(250 * 60):  # 60 s at rest
        sim.step_n([0.0] * 4, 4)
        sample = sim.sensors().gps
        if sample is not None:
            gps = sample
            n, e, _ = plane.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
            errors.append((n - sim.truth().position_ned_m[0], e - sim.truth().position_ned_m[1]))
    errors = np.asarray(errors)
    slow = np.abs(np.convolve(errors[:, 0], np.ones(50) / 50, mode="valid")).max()  # 5 s averages
    white = np.std(np.diff(errors[:, 0])) / math.sqrt(2)
    assert white == pytest.approx(NoiseConfig().gps_noise_h_m, rel=0.3)  # the default white noise is kept
    assert low <= slow <= high
    assert gps.eph_m > NoiseConfig().gps_noise_h_m  # and reported in the accuracy


# -- one world for lockstep and live --------------------------------------------------------------------
def mixed() -> Scenario:
    data = short_data()
    data["vehicle"][1].update(airframe="quad_250", mass_scale=1.2, wind_ned_m_s=[0.0, 2.0, 0.0])
    data["sim"] = {"wind_ned_m_s": [1.0, 0.0, 0.0], "turbulence_m_s": 5.0, "gps": "rtk"}
    data["disturbance"] = [{"vehicle": 1, "kind": "impulse", "start_s": 12.0, "impulse_ned_n_s": [0, 2, 0]}]
    return parse_scenario(data, "mixed.toml")


def test_lockstep_and_the_live_fleet_build_the_same_vehicles() -> None:
    scenario = mixed()
    fleet = lockstep_fleet(scenario)
    live = scenario_fleet(scenario)
    for sysid, setup in ((1, live["setups"][0]), (2, live["setups"][1])):
        sim = fleet.vehicle(sysid).sim
        assert sim.airframe.name == setup.airframe
        assert sim.mass_scale == setup.mass_scale
        assert sim.wind == setup.wind and sim.noise == setup.noise
        assert fleet.vehicle(sysid).disturbances == setup.disturbances
    v1, v2 = live["setups"]
    assert (v2.airframe, v2.mass_scale, v2.wind.mean_ned_m_s) == ("quad_250", 1.2, (0.0, 2.0, 0.0))
    assert v1.wind == WindConfig((1.0, 0.0, 0.0), 5.0)  # sim's wind, with the turbulence
    assert v1.noise.gps_walk_h_m == GPS_PRESETS["rtk"]["gps_walk_h_m"]
    assert v1.disturbances == (Disturbance(12.0, 0.1, (0.0, 20.0, 0.0)),) and not v2.disturbances
    fleet.close()


def test_a_follower_follows_a_kick_on_its_leader() -> None:
    """2 N s east on V1 while it holds at UP: V2, 2 m behind, moves east with it (it follows the real V1). The
    kick's effect is the flight with it less the same flight (same seed, same noise) without it."""
    flights = []
    for kick in (True, False):
        data = short_data()
        if kick:
            data["disturbance"] = [
                {"vehicle": 1, "kind": "impulse", "start_s": 7.0, "impulse_ned_n_s": [0.0, 2.0, 0.0]}
            ]
        flights.append(run_lockstep(parse_scenario(data, "kick.toml")))
    kicked, calm = flights
    n = min(len(kicked.t_s), len(calm.t_s))
    window = (kicked.t_s[:n] > 4.0) & (kicked.t_s[:n] < 9.0)
    east1, east2 = ((kicked.tracks[v][:n, 1] - calm.tracks[v][:n, 1])[window] for v in (1, 2))
    assert east1.max() > 0.3  # the kick moved V1 east (0.41 m today)
    assert east2.max() > 0.5 * east1.max()  # and V2 went with it (0.28 m today)
    assert np.argmax(east2) >= np.argmax(east1)  # after it, not before


def test_the_shipped_disturbed_scenario_parses_with_its_world() -> None:
    s = load_scenario(bundled_scenarios()["paper_disturbed"]).simulation
    assert s.vehicle(2).airframe == "quad_250" and s.sim.wind_ned_m_s == (0.0, 4.0, 0.0)
    assert s.sim.turbulence_m_s > 0 and s.disturbances[0].vehicle == 1 and s.disturbances[0].kind == "impulse"


def test_a_vehicle_an_external_controller_flies_serves_the_simulator_port_in_both_fleets() -> None:
    data = short_data()
    data["vehicle"][1]["hil"] = "px4"
    scenario = parse_scenario(data, "hil.toml")
    fleet = lockstep_fleet(scenario)
    try:
        assert fleet.is_hil(2) and not fleet.is_hil(1)
        assert fleet.vehicle(2) is None and fleet.truth(2).time_us == 0  # physics only: no autopilot of ours
        assert fleet.vehicles[1].link.local == ("127.0.0.1", 4561)  # PX4 SITL instance 1's simulator port
        with pytest.raises(KeyError, match="vehicle 2 is flown by an external controller"):
            fleet.peer_link(2)
    finally:
        fleet.close()
    assert scenario_fleet(scenario)["hil_sysids"] == (2,)
    data["vehicle"][1]["hil_port"] = 5000
    with pytest.raises(ValueError, match="vehicle 2: hil_port = 5000: a live fleet serves this vehicle's .* on 4561"):
        scenario_fleet(parse_scenario(data, "hil.toml"))


def renumbered(data: dict, shift: int) -> dict:
    """The scenario with every vehicle id (and leader) moved up by `shift`."""
    for v in data["vehicle"]:
        v["id"] += shift
        v["leader"] = v["leader"] + shift if v["leader"] else 0
    return data


def test_a_live_fleet_takes_any_consecutive_ids_and_the_first_instance_the_daemon_is_given() -> None:
    """Vehicle id k flies as instance first_instance + k - 1, sysid first_instance + k (logs.ports), in the fleet
    (`sitl --scenario`) as in the daemon (`formation --first-instance`)."""
    from mavfleet.formation.live import open_clients

    assert scenario_fleet(parse_scenario(short_data(), "short.toml"))["first_instance"] == 0
    assert scenario_fleet(parse_scenario(short_data(), "short.toml"), 20)["first_instance"] == 20
    shifted = parse_scenario(renumbered(short_data(), 20), "short21.toml")  # ids 21 and 22: sysids 21 and 22
    assert scenario_fleet(shifted)["first_instance"] == 20
    assert scenario_fleet(shifted, 5)["first_instance"] == 25
    cfg = FleetConfig(**scenario_fleet(shifted, 5))  # the noise is the scenario's, on whatever instances
    assert [cfg.vehicle_seed(i) for i in cfg.instances()] == [shifted.simulation.seed(21), shifted.simulation.seed(22)]
    clients = open_clients(parse_scenario(short_data(), "short.toml").formation, [1, 2], None, first_instance=138)
    try:
        assert [c.sysid for c in clients.values()] == [139, 140]
        assert [c.url for c in clients.values()] == ["udpin://0.0.0.0:14678", "udpin://0.0.0.0:14679"]
    finally:
        for c in clients.values():
            c.link.close()
    data = short_data()
    data["vehicle"][1]["id"] = 3
    with pytest.raises(ValueError, match=r"short.toml: vehicle ids \[1, 3\]: .* must be consecutive"):
        scenario_fleet(parse_scenario(data, "short.toml"))
    with pytest.raises(ValueError, match=r"with --first-instance 253 would be sysids 254..255, outside"):
        scenario_fleet(parse_scenario(short_data(), "short.toml"), 253)
