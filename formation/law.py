"""The formation-law contract: what an agent's law is given each tick and what it returns.

A formation law turns one vehicle's measured state, its leader's state and its leader's plan into
the next command and the vehicle's own plan, which it publishes to its followers. The daemon
(mavfleet.formation.daemon) calls it once per tick and knows nothing else of it: the ND-MPC laws
(mavfleet.formation.mpc_laws) are two implementations, selected by name in
mavfleet.formation.laws. States are in the shared frame: x north, y east (m), theta heading (rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mavfleet.formation.reference import Reference

Configuration = tuple[float, float, float]  # x north (m), y east (m), theta heading (rad), shared frame


@dataclass(frozen=True)
class MeasuredState:
    """An agent's vehicle as its telemetry says: shared-frame position (m), heading (rad), velocity (m/s)."""

    x_m: float
    y_m: float
    theta_rad: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0

    @property
    def configuration(self) -> Configuration:
        return (self.x_m, self.y_m, self.theta_rad)


@dataclass
class Move:
    """What the law commands for the next tick: horizontal velocity (NED m/s) and heading (rad, NaN = keep).

    `plan` holds the moves the law predicts its vehicle makes (horizon x 2, in the law's move
    coordinates: what it publishes to its followers); `commands` the command plan behind them.
    """

    velocity_ne_m_s: tuple[float, float]
    yaw_rad: float
    plan: np.ndarray
    commands: np.ndarray
    solve_ms: float = 0.0
    failed: bool = False


class FormationLaw(Protocol):
    """One vehicle's formation law. Built once per vehicle with its offset d = q_leader - q_self (N, E m).

    horizon: the rows of a plan it publishes and reads; ts_s: its tick period (s); needs_heading:
    whether it reads its vehicle's heading (the daemon asks for ATTITUDE only then); ticks: the
    ticks it has run.
    """

    horizon: int
    ts_s: float
    needs_heading: bool
    ticks: int

    def step(self, own: MeasuredState, leader: Configuration, leader_plan: np.ndarray) -> Move:
        """One tick from the vehicle's measured state, its leader's configuration and plan (horizon x 2)."""
        ...

    def hold(self) -> None:
        """The vehicle stopped (its leader is lost): the next step starts from rest."""
        ...

    def advance(self, config: Configuration, move: np.ndarray) -> Configuration:
        """A configuration after one move of a plan of this law (how a late plan is brought to now)."""
        ...

    def reference_plan(self, reference: Reference, t_s: float) -> np.ndarray:
        """The virtual leader V0's plan at mission time t_s: the reference's next moves in this law's coordinates."""
        ...


def pad_plan(plan: np.ndarray, horizon: int) -> np.ndarray:
    """A leader plan of exactly `horizon` rows: cut, or extended by repeating its last move (zeros if empty)."""
    plan = np.asarray(plan, dtype=float).reshape(-1, 2)
    if len(plan) >= horizon:
        return plan[:horizon]
    last = plan[-1:] if len(plan) else np.zeros((1, 2))
    return np.vstack([plan, np.repeat(last, horizon - len(plan), axis=0)])
