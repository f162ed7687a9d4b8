"""Controller plug-ins: a user class flies one level of the cascade; a broken one hands it back to the built-in."""

from __future__ import annotations

import math

import pytest

from mavfleet.autopilot.plugins import PluginError
from mavfleet.sitl import flight_checks as fc
from mavfleet.sitl.vehicle import SimVehicle

GEOMETRIC = "mavfleet.tools.examples.geometric_attitude:GeometricAttitude"

BROKEN = """
import math, time

class Raises:
    def update(self, setpoint, estimate, dt):
        raise RuntimeError("singular matrix")

class Nan:
    def __init__(self, params):
        self.n = 0
    def update(self, setpoint, estimate, dt):
        self.n += 1
        return (0.0, 0.0, math.nan) if self.n > 10 else (0.0, 0.0, 0.0)

class Slow:
    def update(self, setpoint, estimate, dt):
        time.sleep(0.03)
        return (0.0, 0.0, 0.0)

class Short:
    def update(self, setpoint, estimate, dt):
        return [0.5, 0.5]

class NoUpdate:
    pass


class VelocityP:
    # a user's velocity loop: P on the velocity error, thrust through the hover thrust

    def __init__(self, params):
        self.hover = params["MPC_THR_HOVER"]

    def update(self, setpoint, estimate, dt):
        from mavfleet.autopilot.mathutil import quat_from_body_z_yaw, yaw_from_quat
        from mavfleet.autopilot.setpoints import AttitudeSetpoint

        g = 9.80665
        acc = [2.5 * (s - v) for s, v in zip(setpoint.velocity_ned_m_s, estimate.velocity_ned_m_s)]
        f = [self.hover / g * acc[0], self.hover / g * acc[1], self.hover / g * (acc[2] - g)]
        n = math.sqrt(sum(x * x for x in f))
        yaw = setpoint.yaw_rad if setpoint.yaw_rad == setpoint.yaw_rad else yaw_from_quat(estimate.quaternion)
        return AttitudeSetpoint(quat_from_body_z_yaw((-f[0] / n, -f[1] / n, -f[2] / n), yaw), min(1.0, n))
"""


@pytest.fixture()
def broken(tmp_path, monkeypatch) -> str:
    (tmp_path / "broken_plugins.py").write_text(BROKEN)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "broken_plugins"


def test_a_geometric_attitude_plugin_flies_the_square_within_the_tolerances() -> None:
    m = fc.square_mission("quad_x", plugins={"attitude": GEOMETRIC})
    assert m.reached == [0, 1, 2, 3]
    assert max(m.speeds_m_s) < 0.1 and max(m.errors_m) < 0.4, (m.speeds_m_s, m.errors_m)


def test_a_users_velocity_loop_flies_the_square_under_our_position_loop(broken) -> None:
    m = fc.square_mission("quad_x", plugins={"velocity": f"{broken}:VelocityP"})
    assert m.reached == [0, 1, 2, 3]
    assert max(m.speeds_m_s) < 0.1 and max(m.errors_m) < 0.4, (m.speeds_m_s, m.errors_m)


@pytest.mark.parametrize(
    ("level", "cls", "why"),
    [
        ("attitude", "Raises", "raised RuntimeError: singular matrix"),
        ("rate", "Nan", "returned a NaN"),
        ("attitude", "Slow", "over its 4.0 ms period"),
        ("mixer", "Short", "returned 2 values, not 4"),
    ],
)
def test_a_broken_plugin_is_dropped_with_a_critical_event_and_the_built_in_flies_on(broken, level, cls, why) -> None:
    v = fc.hovering("quad_x", seed=2, plugins={level: f"{broken}:{cls}"})
    v.run(3.0)
    texts = [e.text for e in v.autopilot.drain_events()]
    named = [t for t in texts if t.startswith(f"Plug-in {level} ({broken}:{cls}) ")]
    assert len(named) == 1 and why in named[0] and f"built-in {level} control takes over" in named[0], texts
    assert -v.truth_local()[2] == pytest.approx(5.0, abs=0.3)  # still hovering where it was
    assert all(math.isfinite(x) for x in v.truth_local())


@pytest.mark.parametrize(
    ("plugins", "message"),
    [
        ({"speed": GEOMETRIC}, "plug-in level 'speed': expected one of position, velocity, attitude, rate, mixer"),
        ({"attitude": "no_colon"}, "expected module:Class"),
        ({"attitude": "no_such_module_anywhere:X"}, "cannot import no_such_module_anywhere"),
        ({"attitude": "mavfleet.tools.examples.geometric_attitude:Missing"}, "has no class Missing with update()"),
    ],
)
def test_a_plugin_that_cannot_load_is_refused_at_start_naming_it(plugins, message) -> None:
    with pytest.raises(PluginError, match=message.replace("(", r"\(").replace(")", r"\)")):
        SimVehicle("quad_x", plugins=plugins)


def test_a_scenario_names_a_vehicles_plugins_and_lockstep_and_live_fleets_both_fly_them() -> None:
    import tomllib

    from mavfleet.tools.scenario import ScenarioError, bundled_scenarios, parse_scenario
    from mavfleet.tools.sitl_cli import scenario_fleet
    from tests.strict import lockstep_fleet

    data = tomllib.loads(bundled_scenarios()["paper"].read_text())
    data["vehicle"][1]["plugins"] = {"attitude": GEOMETRIC}
    scenario = parse_scenario(data, "plugins.toml")
    fleet = lockstep_fleet(scenario)
    try:
        assert "attitude" in fleet.vehicle(2).autopilot.plugins and "attitude" not in fleet.vehicle(1).autopilot.plugins
    finally:
        fleet.close()
    assert scenario_fleet(scenario)["setups"][1].plugins == (("attitude", GEOMETRIC),)
    data["vehicle"][1]["plugins"] = {"speed": GEOMETRIC}
    with pytest.raises(ValueError, match=r"vehicle 2: plugins.speed: not a level"):
        scenario_fleet(parse_scenario(data, "plugins.toml"))
    data["vehicle"][1]["plugins"] = {"attitude": 3}
    with pytest.raises(ScenarioError, match=r"vehicle 2: plugins = \{'attitude': 3\}: must be a table"):
        parse_scenario(data, "plugins.toml")


def test_the_cascade_in_one_compiled_call_flies_bit_for_bit_as_its_levels_called_one_by_one(broken) -> None:
    """Without plug-ins a tick runs attitude, rate and mixer in one compiled call (control.inner_loop); with one,
    each level in turn. A plug-in dropped at its first call leaves the built-ins to fly every level in turn: the
    two vehicles must fly and command their rotors to the last bit alike, in a turbulent wind, moving."""
    from mavfleet.sitl.wind import WindConfig

    wind = WindConfig(mean_ned_m_s=(2.0, 3.4, 0.0), turbulence_m_s=5.0)
    one_call = SimVehicle("quad_250", seed=7, wind=wind, trace=False)
    level_by_level = SimVehicle("quad_250", seed=7, wind=wind, trace=False, plugins={"attitude": f"{broken}:Raises"})
    for v in (one_call, level_by_level):
        v.wait_ready()
        v.arm()
        v.takeoff(3.0)
        v.run(8.0)
        for _ in range(150):
            v.set_position_ned(3.0, -2.0, -4.0, yaw_rad=0.7)
            v.run(0.02)
    assert one_call.truth == level_by_level.truth
    assert one_call.autopilot.status == level_by_level.autopilot.status
    assert one_call.truth_local()[0] > 1.0  # it flew toward the setpoint
