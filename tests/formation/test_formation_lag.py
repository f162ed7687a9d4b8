"""The velocity-lag model of the formation MPC: identified on the real autopilot, and what it buys.

The vehicle answers a velocity command as a first-order lag (time constant HolonomicMpcSettings.velocity_lag_s);
the MPC predicts with it from the measured velocity, and learns a velocity bias (offset-free MPC).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavfleet.formation.law import Agent, MeasuredState
from mavfleet.formation.mpc_laws import HolonomicMpcLaw
from mavfleet.formation.mpc_settings import HolonomicMpcSettings
from mavfleet.sitl.flight_checks import hovering

TS = 0.1


@pytest.mark.parametrize("airframe", ["quad_x", "quad_250"])
def test_the_velocity_loop_answers_like_the_first_order_lag_the_mpc_assumes(airframe: str) -> None:
    v = hovering(airframe, seed=3)
    t0, times, speeds = v.time_s, [], []
    for _ in range(200):  # a 1 m/s step north at 50 Hz, altitude held, as the daemon commands
        v.set_velocity_ned(1.0, 0.0, 0.0, down_m=-5.0)
        v.run(0.02)
        times.append(v.time_s - t0)
        speeds.append(v.truth.velocity_ned_m_s[0])
    t, s = np.asarray(times), np.asarray(speeds)
    taus = np.arange(0.1, 1.5, 0.005)
    fit = taus[np.argmin([np.sum((s - (1 - np.exp(-t / tau))) ** 2) for tau in taus])]
    assert abs(fit - HolonomicMpcSettings().velocity_lag_s) <= 0.1, f"{airframe}: tau {fit:.3f} s"
    assert s.max() < 1.05  # no overshoot: first order, not an underdamped second order


class LaggingVehicle:
    """A point mass whose velocity follows its command with a first-order lag, plus a steady drift (m/s)."""

    def __init__(self, tau_s: float, drift_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
        self.p, self.v = np.zeros(2), np.zeros(2)
        self.a = math.exp(-TS / tau_s)
        self.tau = tau_s
        self.drift = np.asarray(drift_m_s)

    def step(self, command: np.ndarray) -> None:
        c = np.asarray(command) + self.drift
        self.p = self.p + c * TS + (self.v - c) * self.tau * (1 - self.a)
        self.v = self.a * self.v + (1 - self.a) * c


def fly(cfg: HolonomicMpcSettings, vehicle: LaggingVehicle, seconds: float = 20.0) -> np.ndarray:
    """The follower keeps d = (2, 0) behind a leader hovering at (2, 0): its error each tick."""
    law = HolonomicMpcLaw(Agent(2, 1, (2.0, 0.0), (-2.0, 0.0)), cfg)
    leader, plan = (2.0, 0.0, 0.0), np.zeros((cfg.horizon, 2))
    vehicle.p = np.array([-2.0, 0.0])  # starts 2 m short of its place
    errors = []
    for _ in range(round(seconds / TS)):
        move = law.track(MeasuredState(*vehicle.p, 0.0, *vehicle.v), leader, plan)
        vehicle.step(np.asarray(move.velocity_ne_m_s))
        errors.append(np.asarray(leader[:2]) - vehicle.p - np.array([2.0, 0.0]))
    return np.asarray(errors)


def test_the_lag_model_settles_a_lagging_vehicle_the_instant_model_overshoots() -> None:
    lagged = fly(HolonomicMpcSettings(velocity_lag_s=0.5), LaggingVehicle(0.5))
    instant = fly(HolonomicMpcSettings(velocity_lag_s=0.0), LaggingVehicle(0.5))
    overshoot = {name: max(0.0, -e[:, 0].min()) for name, e in (("lag", lagged), ("instant", instant))}
    # 6 % of the 2 m step with the lag model (1.8 % without eq. 17's bound on the increments);
    # 69 % when the MPC believes every move happens at once
    assert overshoot["lag"] < 0.1 * 2.0, overshoot
    assert overshoot["instant"] > 0.5 * 2.0, overshoot
    assert np.abs(lagged[-20:]).max() < 0.01


def test_the_bias_observer_removes_the_offset_a_steady_drift_leaves() -> None:
    drift = (0.0, 0.3)  # m/s the vehicle gets beyond its command, as a velocity loop in wind may
    learning = fly(HolonomicMpcSettings(velocity_lag_s=0.5), LaggingVehicle(0.5, drift), seconds=40.0)
    blind = fly(HolonomicMpcSettings(velocity_lag_s=0.5, bias_gain=0.0), LaggingVehicle(0.5, drift), seconds=40.0)
    assert np.abs(learning[-50:, 1]).max() < 0.01
    assert np.abs(blind[-50:, 1]).min() > 0.03  # without it the drift holds a steady offset


def test_bad_lag_settings_name_the_key() -> None:
    with pytest.raises(ValueError, match="mpc.velocity_lag_s = -0.1"):
        HolonomicMpcSettings(velocity_lag_s=-0.1)
    with pytest.raises(ValueError, match="mpc.bias_gain = 2"):
        HolonomicMpcSettings(bias_gain=2)


def test_the_leader_observer_trusts_the_plan_for_what_it_said_and_the_measurement_for_the_rest() -> None:
    from mavfleet.formation.agent import LeaderObserver

    cfg = HolonomicMpcSettings(horizon=5)
    plan = np.tile([0.1, 0.0], (5, 1))  # the leader says it flies north at 1 m/s
    rng = np.random.default_rng(1)
    law = HolonomicMpcLaw(Agent(1, 0, (0.0, 0.0), (0.0, 0.0)), cfg)
    raw, seen = LeaderObserver(1.0, law), LeaderObserver(0.2, law)
    errors_raw, errors_seen, kick_seen = [], [], []
    for k in range(300):
        true = (0.1 * k + (0.5 if k >= 200 else 0.0), 0.0, 0.0)  # a 0.5 m jump it did not plan, at k = 200
        noisy = (true[0] + 0.02 * rng.standard_normal(), true[1], 0.0)
        a, b = raw.update(noisy, plan, k * 100_000), seen.update(noisy, plan, k * 100_000)
        if 20 <= k < 200:
            errors_raw.append(a[0] - true[0])
            errors_seen.append(b[0] - true[0])
        if k >= 200:
            kick_seen.append(true[0] - b[0])
    assert np.std(errors_seen) < 0.5 * np.std(errors_raw)  # the plan carries the motion, the noise is blended down
    assert abs(np.mean(errors_seen)) < 0.005  # and it does not lag a leader that flies its plan
    assert kick_seen[0] > 0.35 and abs(np.mean(kick_seen[15:])) < 0.02  # a real jump is taken in within 1.5 s
    assert raw.update((1.0, 2.0, 0.3), plan, 400 * 100_000) == (1.0, 2.0, 0.3)  # gain 1: the measurement


def test_a_bad_leader_filter_gain_names_the_key() -> None:
    import tomllib
    from pathlib import Path

    from mavfleet.tools.scenario import ScenarioError, parse_scenario

    data = tomllib.loads((Path(__file__).parents[1] / "scenarios" / "short.toml").read_text())
    for bad in (0.0, 1.5):
        data["mpc"] = {"leader_filter_gain": bad}
        with pytest.raises(ScenarioError, match=f"mpc.leader_filter_gain = {bad}"):
            parse_scenario(dict(data), "short.toml")
    data["mpc"], data["daemon"] = {}, {"leader_filter_gain": 0.2}  # where it was: the error says where it is
    with pytest.raises(ScenarioError, match="daemon.leader_filter_gain: moved to mpc.leader_filter_gain"):
        parse_scenario(dict(data), "short.toml")
