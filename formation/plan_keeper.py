"""What both MPC agents do around a solve: warm start, the bounds check, the fallback plan."""

from __future__ import annotations

import numpy as np


def shift(plan: np.ndarray) -> np.ndarray:
    """A plan one step later: drop the first move, repeat the last (the warm start and the fallback)."""
    flat = np.asarray(plan).reshape(-1)
    return np.concatenate([flat[2:], flat[-2:]])


class PlanKeeper:
    """Keeps an agent's last plan (p moves of 2 inputs); accepts a solution only within eqs. (16)-(17).

    u_max and du_max are the per-input bounds on a move and on its change between steps.
    """

    def __init__(self, horizon: int, u_max: tuple[float, float], du_max: tuple[float, float]) -> None:
        self.horizon = horizon
        self.u_max = np.tile(u_max, horizon)
        self.du_max = np.tile(du_max, horizon)
        self.warm = np.zeros(2 * horizon)
        self.last_plan = np.zeros(2 * horizon)
        self.failures = 0

    def accept(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The plan to fly (p x 2): u if usable, else the previous plan shifted by one step."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if not self.feasible(u, np.asarray(u_prev, dtype=float)):
            self.failures += 1
            u = shift(self.last_plan)
        self.last_plan = u
        self.warm = shift(u)
        return u.reshape(self.horizon, 2)

    def feasible(self, u: np.ndarray, u_prev: np.ndarray, tol: float = 1e-6) -> bool:
        """Finite and within the bounds on the moves and on their increments (the first against u_prev)."""
        if not np.all(np.isfinite(u)) or np.any(np.abs(u) > self.u_max + tol):
            return False
        increments = np.diff(np.concatenate([u_prev, u]).reshape(-1, 2), axis=0).reshape(-1)
        return bool(np.all(np.abs(increments) <= self.du_max + tol))
