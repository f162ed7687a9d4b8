"""One formation agent A_i: from its own measured state, its leader's state and plan, the next command.

`FollowerAgent` runs the ND-MPC of section 4.5 for every vehicle, V1 included: V1's leader is
the virtual V0 (`VirtualLeader`), whose state is the reference and whose plan is the
reference's next p moves. Every solve starts from the vehicle's measured state (position,
velocity, heading from its telemetry, in the shared frame): the loop is closed on what the
vehicles did, and the published plan is the vehicle's predicted moves from there.
States are in the shared frame: x north, y east (m), theta heading (rad).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from mavfleet.formation.holonomic_mpc import HolonomicMpc
from mavfleet.formation.mpc_config import MpcConfig
from mavfleet.formation.reference import Reference
from mavfleet.formation.unicycle_mpc import UnicycleMpc


@dataclass(frozen=True)
class MeasuredState:
    """An agent's vehicle as its telemetry says: shared-frame position (m), heading (rad), velocity (m/s)."""

    x_m: float
    y_m: float
    theta_rad: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0

    @property
    def configuration(self) -> tuple[float, float, float]:
        return (self.x_m, self.y_m, self.theta_rad)


@dataclass
class Move:
    """What the agent commands for the next Ts: horizontal velocity (NED m/s) and heading (rad, NaN = keep).

    `commands` is the optimal command plan (p x 2), `plan` the moves it predicts the vehicle makes
    (p x 2, what it publishes to its followers).
    """

    velocity_ne_m_s: tuple[float, float]
    yaw_rad: float
    plan: np.ndarray
    commands: np.ndarray
    solve_ms: float = 0.0
    failed: bool = False


def build_solver(cfg: MpcConfig) -> HolonomicMpc | UnicycleMpc:
    return HolonomicMpc(cfg) if cfg.model == "holonomic" else UnicycleMpc(cfg)


def pad_plan(plan: np.ndarray, horizon: int) -> np.ndarray:
    """A leader plan of exactly `horizon` rows: cut, or extended by repeating its last move (zeros if empty)."""
    plan = np.asarray(plan, dtype=float).reshape(-1, 2)
    if len(plan) >= horizon:
        return plan[:horizon]
    last = plan[-1:] if len(plan) else np.zeros((1, 2))
    return np.vstack([plan, np.repeat(last, horizon - len(plan), axis=0)])


class FollowerAgent:
    def __init__(self, offset_m: tuple[float, float], cfg: MpcConfig, offset_theta_rad: float = 0.0) -> None:
        self.cfg = cfg
        self.offset = np.array(offset_m, dtype=float)
        self.offset_theta = offset_theta_rad
        self.solver = build_solver(cfg)
        self.u_prev = np.zeros(2)
        self.bias = np.zeros(2)  # velocity (NED m/s) the vehicle gets beyond its command
        self._predicted_v: np.ndarray | None = None  # the velocity the model expects at the next tick
        self.ticks = 0

    def step(self, own: MeasuredState, leader: tuple[float, float, float], leader_plan: np.ndarray) -> Move:
        """own: the vehicle as measured; leader: its (x, y, theta); leader_plan: its predicted moves (p x 2)."""
        lead = pad_plan(leader_plan, self.cfg.horizon)
        failures = self.solver.failures
        t0 = time.perf_counter()
        v0 = np.array([own.vx_m_s, own.vy_m_s])
        self._learn_bias(v0)
        a = self.cfg.lag_pole
        if self.cfg.model == "holonomic":
            d = np.array([leader[0] - own.x_m, leader[1] - own.y_m])
            commands = self.solver.solve(d, self.offset, lead, self.u_prev, v0, self.bias)
            plan = self.solver.predicted_moves(commands, v0, self.bias)
            velocity = (commands[0, 0] / self.cfg.ts_s, commands[0, 1] / self.cfg.ts_s)
            yaw = float("nan")
            self._predicted_v = a * v0 + (1 - a) * (np.asarray(velocity) + self.bias)
        else:
            c, s = math.cos(own.theta_rad), math.sin(own.theta_rad)
            speed0 = own.vx_m_s * c + own.vy_m_s * s  # measured speed along the heading
            offset = (*self.offset, self.offset_theta)
            commands = self.solver.solve(own.configuration, leader, offset, lead, self.u_prev, speed0)
            plan = self.solver.predicted_moves(commands, speed0)
            v, w = commands[0] / self.cfg.ts_s
            velocity = (v * c, v * s)
            yaw = own.theta_rad + w * self.cfg.ts_s
            self._predicted_v = (a * speed0 + (1 - a) * v) * np.array([c, s])
        solve_ms = (time.perf_counter() - t0) * 1e3
        self.u_prev = commands[0].copy()
        self.ticks += 1
        failed = self.solver.failures > failures
        return Move((float(velocity[0]), float(velocity[1])), float(yaw), plan, commands, solve_ms, failed)

    def _learn_bias(self, v_measured: np.ndarray) -> None:
        """Offset-free MPC: move the bias by bias_gain of what the model missed since the last tick."""
        if self._predicted_v is not None:
            self.bias = self.bias + self.cfg.bias_gain * (v_measured - self._predicted_v)

    def hold(self) -> None:
        """The vehicle stopped (leader lost): the next solve starts from rest."""
        self.u_prev = np.zeros(2)
        self._predicted_v = None


class VirtualLeader:
    """V0, the virtual leader of V1: the reference's state, plan and altitude at mission time."""

    def __init__(self, reference: Reference, cfg: MpcConfig) -> None:
        self.reference = reference
        self.cfg = cfg

    def state(self, t_s: float) -> tuple[float, float, float]:
        """V0's configuration (x, y m, theta rad) at mission time t_s."""
        pos = self.reference.sample(t_s)[0]
        return (pos[0], pos[1], self.heading(t_s))

    def plan(self, t_s: float) -> np.ndarray:
        """V0's next p moves from t_s: displacements (holonomic) or (v Ts, omega Ts) (unicycle)."""
        moves = self.reference.plan(t_s, self.cfg.horizon, self.cfg.ts_s)
        if self.cfg.model == "holonomic":
            return np.asarray(moves)
        headings = [self.reference.heading(t_s + h * self.cfg.ts_s) for h in range(self.cfg.horizon + 1)]
        turns = [float(np.angle(np.exp(1j * (b - a)))) for a, b in pairwise(headings)]
        return np.asarray([(np.hypot(*m), w) for m, w in zip(moves, turns, strict=True)])

    def heading(self, t_s: float) -> float:
        """V0's heading (rad from north) for the unicycle model: along the leg flown or next flown."""
        return self.reference.heading(t_s)

    def altitude(self, t_s: float) -> tuple[float, float]:
        """The formation's altitude at mission time t_s: down (m, shared frame) and its rate (m/s)."""
        pos, vel = self.reference.sample(t_s)
        return pos[2], vel[2]


class LeaderObserver:
    """The leader as a follower sees it: its measured state blended with where its own plan took it.

    Each fresh message, the previous estimate is advanced along the leader's previous plan by the
    time since (the moves it said it would make), then moved `gain` of the way to the measured
    state (gain 1: the measurement as it is). The plan carries what the leader commands itself,
    the measurement what really happened (a kick, a gust), at a time constant of
    -Ts / ln(1 - gain): 0.45 s for 0.2 at Ts = 0.1 s. Positions m, heading rad (taken as measured).
    """

    def __init__(self, gain: float, cfg: MpcConfig) -> None:
        self.gain = gain
        self.cfg = cfg
        self._last: tuple[tuple[float, float, float], np.ndarray, int] | None = None

    def update(
        self, measured: tuple[float, float, float], plan: np.ndarray, time_us: int
    ) -> tuple[float, float, float]:
        """The leader's (x, y, theta) at time_us (its own clock, us) from its measured state and plan."""
        estimate = measured
        if self._last is not None and self.gain < 1.0:
            state, last_plan, last_us = self._last
            steps = max(0, min(round((time_us - last_us) * 1e-6 / self.cfg.ts_s), len(last_plan)))
            for move in last_plan[:steps]:
                state = advance(state, move, self.cfg.model)
            g = self.gain
            estimate = (state[0] + g * (measured[0] - state[0]), state[1] + g * (measured[1] - state[1]), measured[2])
        self._last = (estimate, np.asarray(plan), time_us)
        return estimate

    def reset(self) -> None:
        self._last = None


def advance(config: tuple, move: np.ndarray, model: str) -> tuple:
    """The configuration after one move: eq. (13) (displacement N, E) or eq. (4) (v Ts, omega Ts)."""
    x, y, theta = config[:3]
    if model == "holonomic":
        return (x + move[0], y + move[1], theta, *config[3:])
    return (x + math.cos(theta) * move[0], y + math.sin(theta) * move[0], theta + move[1], *config[3:])
