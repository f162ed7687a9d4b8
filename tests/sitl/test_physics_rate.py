"""The physics rate a user may choose (a scenario's sim.physics_rate_hz, `mavfleet sitl --physics-rate`): the
vehicles step JSBSim that often and fly as they do at the default 1 kHz; bad rates are refused, named."""

from __future__ import annotations

import functools
import math
import tomllib
from pathlib import Path

import pytest

from mavfleet.sitl import GeodeticPoint
from mavfleet.sitl.fleet import fleet_table
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import build_hil_vehicle, build_vehicle
from mavfleet.sitl.flight_checks import hovering
from mavfleet.sitl.vehicle_setup import VehicleSetup
from mavfleet.tools.bench.fleet import gcs_sink
from mavfleet.tools.formation_run import format_table
from mavfleet.tools.scenario import ScenarioError, load_scenario, parse_scenario
from tests.strict import lockstep_fleet, run_lockstep

SHORT = Path(__file__).parents[1] / "scenarios" / "short.toml"
HOME = GeodeticPoint(47.397742, 8.545594, 488.0)


@functools.cache  # the 1 kHz flight serves both parametrisations
def _hold_error_m(rate_hz: int) -> tuple[float, float]:
    """A 5 m hover's RMS distance from the setpoint over 4 s after a 5 m step north, and the physics steps a tick."""
    v = hovering("quad_x", seed=3, trace=False, physics_rate_hz=rate_hz)
    steps, ticks = v.sim.stats.physics_steps, v._tick
    errors = []
    for _ in range(400):  # 8 s at 50 Hz: the step, then the hold
        v.set_position_ned(5.0, 0.0, -5.0)
        v.run(0.02)
        errors.append(math.dist(v.truth_local(), (5.0, 0.0, -5.0)))
    v.land()
    v.run_until(lambda: not v.armed, timeout_s=40.0)
    hold = errors[-200:]
    return math.sqrt(sum(e * e for e in hold) / len(hold)), steps / ticks


@pytest.mark.parametrize("rate_hz", [250, 500])
def test_a_vehicle_stepped_less_often_flies_steps_holds_and_lands_as_at_the_default_rate(rate_hz: int) -> None:
    default, default_steps = _hold_error_m(1000)
    error, steps = _hold_error_m(rate_hz)
    assert default_steps == 4 and steps == rate_hz / 250  # physics steps a 250 Hz control tick
    assert error < 0.1 and error == pytest.approx(default, abs=0.02)


@pytest.mark.parametrize(("rate", "message"), [(300, "= 300: must be a multiple"), (750, "= 750"),
                                               (True, "= True"), ("fast", "= 'fast'"), (20000, "= 20000")])  # fmt: skip
def test_a_scenario_with_a_bad_physics_rate_is_refused_naming_key_and_value(rate, message: str) -> None:
    data = tomllib.loads(SHORT.read_text())
    data.setdefault("sim", {})["physics_rate_hz"] = rate
    with pytest.raises(ScenarioError, match=f"sim.physics_rate_hz {message}"):
        parse_scenario(data, "short.toml")


@pytest.mark.slow
def test_a_scenarios_physics_rate_flies_its_lockstep_formation_within_the_same_bounds() -> None:
    scenario = load_scenario(SHORT, ["sim.physics_rate_hz=500"])
    fleet = lockstep_fleet(scenario)
    try:
        assert {v.physics.physics_rate_hz for v in fleet.vehicles} == {500}
    finally:
        fleet.close()
    result = run_lockstep(scenario)
    v2 = result.followers[1]
    assert v2.whole.rms_x_m < 0.05 and v2.whole.rms_y_m < 0.05, format_table(result)
    assert any("vehicle 2: landed and disarmed" in line for line in result.log)
    assert result.stream_sha256 != run_lockstep(load_scenario(SHORT)).stream_sha256  # it did change the physics


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"physics_rate_hz": 300},
            "physics_rate_hz 300: must be a multiple of the control rate, IMU_GYRO_RATEMAX=250 Hz",
        ),
        ({"physics_rate_hz": 400}, "physics_rate_hz 400: must be a multiple of the control rate, IMU_GYRO_RATEMAX=250"),
        ({"physics_rate_hz": 500, "params": {"IMU_GYRO_RATEMAX": 400.0}}, "physics_rate_hz 500: must be a multiple"),
        ({"physics_rate_hz": 50}, "physics_rate_hz 50: must be a multiple"),
    ],
)
def test_a_fleet_with_a_bad_physics_rate_is_refused_before_anything_starts(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FleetConfig(**kwargs)


def test_the_fleets_physics_rate_reaches_every_vehicle_ours_and_the_simulator_ports() -> None:
    sink = gcs_sink()
    cfg = FleetConfig(count=2, first_instance=236, gcs_remote_port=sink.getsockname()[1], physics_rate_hz=500,
                      hil="px4", hil_sysids=(238,))  # fmt: skip
    ours, theirs = build_vehicle(cfg, 236), build_hil_vehicle(cfg, 237)
    try:
        assert ours.vehicle.sim.physics_rate_hz == 500 and theirs.physics.physics_rate_hz == 500
    finally:
        ours.close()
        theirs.close()
        sink.close()
    assert fleet_table(cfg).startswith("2 x quad_x at 1x real time, physics at 500 Hz\n")
    assert "physics" not in fleet_table(FleetConfig(count=1)).splitlines()[0]  # the default goes unsaid
    assert VehicleSetup().physics_rate_hz == 1000


RATES = [50, 100, 125, 200, 250, 300, 400, 500, 750, 1000, 1250, 2000, 3000, 5000, 10000, 12500, 20000, True, "fast"]


@pytest.mark.parametrize("rate", RATES, ids=repr)
def test_every_way_in_takes_and_refuses_the_same_physics_rates(rate) -> None:
    """One rule (sitl.physics_rate) behind the scenario key, the fleet, a vehicle's setup and its physics."""
    from mavfleet.sitl.physics_rate import physics_rate_problem
    from mavfleet.sitl.quadrotor import QuadrotorSim

    data = tomllib.loads(SHORT.read_text())
    data.setdefault("sim", {})["physics_rate_hz"] = rate
    ways = {
        "scenario": lambda: parse_scenario(data, "short.toml"),
        "fleet": lambda: FleetConfig(physics_rate_hz=rate),
        "setup": lambda: VehicleSetup(physics_rate_hz=rate),
        "physics": lambda: QuadrotorSim("quad_x", physics_rate_hz=rate),
    }
    valid = physics_rate_problem(rate) is None
    assert valid == (rate in (250, 500, 1000, 1250, 2000, 5000, 10000))
    for way, build in ways.items():
        if valid:
            build()
        else:
            with pytest.raises(ValueError, match="must be a multiple of"):
                build()
                pytest.fail(f"{way} took physics rate {rate!r}")


def test_no_module_writes_a_physics_rate_rule_of_its_own() -> None:
    """A `%` on a physics rate anywhere but sitl/physics_rate.py is a second rule (as seven were once)."""
    import ast
    import importlib

    floors = [Path(importlib.import_module(f"mavfleet.{f}").__file__).parent
              for f in ("logs", "autopilot", "formation", "sitl", "tools")]  # fmt: skip
    found, read = [], 0
    for path in (p for floor in floors for p in floor.rglob("*.py")):
        if path.name == "physics_rate.py":
            continue
        read += 1
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mod):
                text = ast.unparse(node)
                if "physics_rate" in text or text.startswith("1000000 %"):
                    found.append(f"{path.name}:{node.lineno}: {text}")
    assert read > 100 and not found, found
