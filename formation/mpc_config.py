"""The agents' MPC settings (eq. 21 weights, horizon, eqs. 16-17 bounds), shared by both models."""

from __future__ import annotations

import math
from dataclasses import dataclass

MODELS = ("holonomic", "unicycle")
INPUT_PENALTIES = ("absolute", "leader_relative")


@dataclass(frozen=True)
class MpcConfig:
    """Weights, horizon and bounds. Speeds in m/s, accelerations in m/s^2, angles in rad, Ts in s.

    model: "holonomic" (eq. 13, the quadrotor in the horizontal plane, a QP) or "unicycle"
    (eqs. 3-12, configuration [x, y, theta], inputs [v, omega], a nonlinear problem solved by
    one Gauss-Newton real-time iteration per tick). input_penalty: "absolute" is eq. (21)'s
    mu ||u_i||^2; "leader_relative" penalises mu ||u_i - u_j||^2, the follower's move relative
    to its leader's plan, which removes the steady lag that mu causes in transits.
    """

    model: str = "holonomic"
    horizon: int = 20
    rho_x: float = 3.8
    rho_y: float = 3.8
    rho_theta: float = 0.5  # unicycle only: weight of the sin(theta/2) heading term of eq. (19)
    mu: float = 0.1
    input_penalty: str = "absolute"
    ts_s: float = 0.1
    v_max_m_s: float = 3.0
    a_max_m_s2: float = 2.0
    w_max_rad_s: float = 1.5  # unicycle only: turn rate bound
    alpha_max_rad_s2: float = 3.0  # unicycle only: turn acceleration bound
    solver: str = "daqp"  # qpOASES works too but prints its licence banner whenever a solver is built

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"mpc.model = {self.model!r}: must be one of {', '.join(MODELS)}")
        if self.input_penalty not in INPUT_PENALTIES:
            raise ValueError(f"mpc.input_penalty = {self.input_penalty!r}: must be one of {', '.join(INPUT_PENALTIES)}")
        if not isinstance(self.horizon, int) or isinstance(self.horizon, bool) or self.horizon < 1:
            raise ValueError(f"mpc.horizon = {self.horizon!r}: must be an integer >= 1")
        for name in ("rho_x", "rho_y", "rho_theta", "mu"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise ValueError(f"mpc.{name} = {v!r}: must be a finite number >= 0")
        if self.rho_x + self.rho_y + self.mu <= 0:
            raise ValueError("mpc.rho_x, mpc.rho_y, mpc.mu: cannot all be 0")
        for name in ("ts_s", "v_max_m_s", "a_max_m_s2", "w_max_rad_s", "alpha_max_rad_s2"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"mpc.{name} = {v!r}: must be a finite number > 0 (a bound with min > max)")
        if self.solver not in ("qpoases", "daqp", "osqp"):
            raise ValueError(f"mpc.solver = {self.solver!r}: must be qpoases, daqp or osqp")

    @property
    def du_max_m(self) -> float:
        """Eq. (17): the largest change of a per-Ts displacement between two steps (m)."""
        return self.a_max_m_s2 * self.ts_s**2

    @property
    def u_max_m(self) -> float:
        """Eq. (16): the largest displacement in one Ts along an axis (m)."""
        return self.v_max_m_s * self.ts_s
