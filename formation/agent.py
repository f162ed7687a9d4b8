"""One formation agent A_i: from its own state, its leader's state and plan, the next move.

`FollowerAgent` runs the ND-MPC of section 4.5 for a vehicle whose leader is another vehicle;
`ReferenceAgent` is vehicle V1 following the virtual V0, which flies the reference exactly:
its command is the reference itself and its published plan is V0's next p moves.
States are in the shared frame: x north, y east (m), theta heading (rad).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from mavfleet.formation.holonomic_mpc import HolonomicMpc
from mavfleet.formation.mpc_config import MpcConfig
from mavfleet.formation.reference import Reference
from mavfleet.formation.unicycle_mpc import UnicycleMpc


@dataclass
class Move:
    """What the agent commands for the next Ts: horizontal velocity (NED m/s) and heading (rad, NaN = keep)."""

    velocity_ne_m_s: tuple[float, float]
    yaw_rad: float
    plan: np.ndarray  # p x 2, the published optimal plan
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
        self.ticks = 0

    def step(self, own: tuple[float, float, float], leader: tuple[float, float, float], leader_plan) -> Move:
        """own and leader are (x, y, theta); leader_plan is the leader's last optimal plan (p x 2)."""
        lead = pad_plan(leader_plan, self.cfg.horizon)
        failures = self.solver.failures
        t0 = time.perf_counter()
        if self.cfg.model == "holonomic":
            d = np.array([leader[0] - own[0], leader[1] - own[1]])
            plan = self.solver.solve(d, self.offset, lead, self.u_prev)
            velocity = (plan[0, 0] / self.cfg.ts_s, plan[0, 1] / self.cfg.ts_s)
            yaw = float("nan")
        else:
            plan = self.solver.solve(own, leader, (*self.offset, self.offset_theta), lead, self.u_prev)
            v, w = plan[0] / self.cfg.ts_s
            velocity = (v * np.cos(own[2]), v * np.sin(own[2]))
            yaw = own[2] + w * self.cfg.ts_s
        solve_ms = (time.perf_counter() - t0) * 1e3
        self.u_prev = plan[0].copy()
        self.ticks += 1
        return Move(
            (float(velocity[0]), float(velocity[1])), float(yaw), plan, solve_ms, self.solver.failures > failures
        )

    def hold(self) -> None:
        """The vehicle stopped (leader lost): the next solve starts from rest."""
        self.u_prev = np.zeros(2)


class ReferenceAgent:
    """V1: flies V0's reference (position with velocity feed-forward) and publishes V0's plan."""

    def __init__(self, reference: Reference, cfg: MpcConfig) -> None:
        self.reference = reference
        self.cfg = cfg

    def plan(self, t_s: float) -> np.ndarray:
        moves = self.reference.plan(t_s, self.cfg.horizon, self.cfg.ts_s)
        if self.cfg.model == "holonomic":
            return np.asarray(moves)
        headings = [self.reference.heading(t_s + h * self.cfg.ts_s) for h in range(self.cfg.horizon + 1)]
        turns = [float(np.angle(np.exp(1j * (b - a)))) for a, b in pairwise(headings)]
        return np.asarray([(np.hypot(*m), w) for m, w in zip(moves, turns, strict=True)])

    def heading(self, t_s: float) -> float:
        """V0's heading (rad from north) for the unicycle model: along the leg flown or next flown."""
        return self.reference.heading(t_s)

    def setpoint(self, t_s: float):
        """(position m, velocity m/s, acceleration m/s^2), NED, of V0 at mission time t_s."""
        return self.reference.sample_full(t_s)
