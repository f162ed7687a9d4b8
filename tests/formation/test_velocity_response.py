"""Each vehicle's velocity response identified from its own telemetry: on a known first-order vehicle, and on
the real autopilot with one vehicle's velocity loop made twice as slow by its PX4 parameter."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from mavfleet.formation.velocity_response import VelocityResponse
from mavfleet.tools.scenario import ScenarioError, bundled_scenarios, load_scenario
from tests.strict import run_lockstep

SCENARIOS = Path(__file__).parents[1] / "scenarios"

TS = 0.1


def fly(tau_s: float, gain: float, commands: np.ndarray, wind_m_s: float = 0.0) -> VelocityResponse:
    """A point whose velocity follows gain x its command through a first-order lag, measured a tick late."""
    found = VelocityResponse(TS, prior_tau_s=0.5, min_samples=50)
    a = math.exp(-TS / tau_s)
    v = np.zeros(2)
    measured = v.copy()
    rng = np.random.default_rng(4)
    for k, c in enumerate(commands):
        found.update(k * 100_000, measured + 0.005 * rng.standard_normal(2), c)
        measured = v.copy()  # what the telemetry says lags the vehicle by a tick
        v = a * v + (1 - a) * (gain * c + wind_m_s)
    return found


def test_a_known_response_is_identified_per_axis() -> None:
    steps = np.repeat(np.random.default_rng(2).uniform(-2, 2, (40, 2)), 20, axis=0)  # a new command every 2 s
    found = fly(1.0, 0.8, steps, wind_m_s=0.3)
    assert found.ready
    tau, gain = found.response()
    assert np.allclose(tau, 1.0, rtol=0.05) and np.allclose(gain, 0.8, rtol=0.05), (tau, gain)


def test_a_vehicle_that_only_hovers_keeps_the_prior() -> None:
    found = fly(1.0, 0.8, np.zeros((400, 2)))
    assert not found.ready and found.samples.tolist() == [0, 0]
    tau, gain = found.response()
    assert tau.tolist() == [0.5, 0.5] and gain.tolist() == [1.0, 1.0]


@pytest.mark.slow
def test_a_slow_velocity_loop_is_identified_in_flight_on_the_real_autopilot(tmp_path) -> None:
    # vee with V2's MPC_XY_VEL_P_ACC halved (paper_slow_v2's change): from truth, a step response's time
    # constant 0.99 s against 0.52 s; the four agents identify theirs from telemetry in a 26 s mission
    path = tmp_path / "vee_slow_v2.toml"
    slow = "id = 2\nleader = 1\nparams = { MPC_XY_VEL_P_ACC = 1.25 }\n"
    path.write_text((SCENARIOS / "vee.toml").read_text().replace("id = 2\nleader = 1\n", slow, 1))
    result = run_lockstep(load_scenario(path, ["mpc.identify_response=true"]))
    found = {
        int(m.group(1)): (float(m.group(2)), float(m.group(3)))
        for line in result.log
        if (m := re.match(r"vehicle (\d): velocity response identified: tau ([\d.]+)/([\d.]+) s", line))
    }
    assert set(found) == {1, 2, 3, 4}, result.log
    for axis in (0, 1):  # 0.85 and 0.91 s for V2, 0.41-0.48 s for the others
        others = np.mean([found[v][axis] for v in (1, 3, 4)])
        assert 1.6 < found[2][axis] / others < 2.4, found
    assert result.solver_failures == 0


def test_a_vehicles_params_are_checked_by_name_and_range(tmp_path) -> None:
    text = bundled_scenarios()["paper_slow_v2"].read_text()
    for bad, message in (
        ("MPC_XY_VEL_P = 1.25", "vehicle 2: params: unknown parameter 'MPC_XY_VEL_P'; did you mean"),
        ("MPC_XY_VEL_P_ACC = 99.0", "vehicle 2: params: MPC_XY_VEL_P_ACC: value 99.0 outside"),
    ):
        path = tmp_path / "bad.toml"
        path.write_text(text.replace("MPC_XY_VEL_P_ACC = 1.25", bad))
        with pytest.raises(ScenarioError, match=message):
            load_scenario(path)
