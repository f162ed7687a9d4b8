"""The velocity-lag model of the formation MPC: identified on the real autopilot, and what it buys.

The vehicle answers a velocity command as a first-order lag (time constant MpcConfig.velocity_lag_s);
the MPC predicts with it from the measured velocity, and learns a velocity bias (offset-free MPC).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavfleet.formation.agent import FollowerAgent, MeasuredState
from mavfleet.formation.mpc_config import MpcConfig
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
    assert abs(fit - MpcConfig().velocity_lag_s) <= 0.1, f"{airframe}: tau {fit:.3f} s"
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


def fly(cfg: MpcConfig, vehicle: LaggingVehicle, seconds: float = 20.0) -> np.ndarray:
    """The follower keeps d = (2, 0) behind a leader hovering at (2, 0): its error each tick."""
    agent = FollowerAgent((2.0, 0.0), cfg)
    leader, plan = (2.0, 0.0, 0.0), np.zeros((cfg.horizon, 2))
    vehicle.p = np.array([-2.0, 0.0])  # starts 2 m short of its place
    errors = []
    for _ in range(round(seconds / TS)):
        move = agent.step(MeasuredState(*vehicle.p, 0.0, *vehicle.v), leader, plan)
        vehicle.step(np.asarray(move.velocity_ne_m_s))
        errors.append(np.asarray(leader[:2]) - vehicle.p - agent.offset)
    return np.asarray(errors)


def test_the_lag_model_settles_a_lagging_vehicle_the_instant_model_overshoots() -> None:
    lagged = fly(MpcConfig(velocity_lag_s=0.5), LaggingVehicle(0.5))
    instant = fly(MpcConfig(velocity_lag_s=0.0), LaggingVehicle(0.5))
    overshoot = {name: max(0.0, -e[:, 0].min()) for name, e in (("lag", lagged), ("instant", instant))}
    # 6 % of the 2 m step with the lag model (1.8 % without eq. 17's bound on the increments);
    # 69 % when the MPC believes every move happens at once
    assert overshoot["lag"] < 0.1 * 2.0, overshoot
    assert overshoot["instant"] > 0.5 * 2.0, overshoot
    assert np.abs(lagged[-20:]).max() < 0.01


def test_the_bias_observer_removes_the_offset_a_steady_drift_leaves() -> None:
    drift = (0.0, 0.3)  # m/s the vehicle gets beyond its command, as a velocity loop in wind may
    learning = fly(MpcConfig(velocity_lag_s=0.5), LaggingVehicle(0.5, drift), seconds=40.0)
    blind = fly(MpcConfig(velocity_lag_s=0.5, bias_gain=0.0), LaggingVehicle(0.5, drift), seconds=40.0)
    assert np.abs(learning[-50:, 1]).max() < 0.01
    assert np.abs(blind[-50:, 1]).min() > 0.03  # without it the drift holds a steady offset


def test_bad_lag_settings_name_the_key() -> None:
    with pytest.raises(ValueError, match="mpc.velocity_lag_s = -0.1"):
        MpcConfig(velocity_lag_s=-0.1)
    with pytest.raises(ValueError, match="mpc.bias_gain = 2"):
        MpcConfig(bias_gain=2)
