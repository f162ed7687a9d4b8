"""The ND-MPC laws' settings (eq. 21 weights, horizon, eqs. 16-17 bounds): one class per law, shared fields first."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from mavfleet.logs.spec_checks import check_range

INPUT_PENALTIES = ("absolute", "leader_relative")
SOLVERS = ("qpoases", "daqp", "osqp")
MAX_HORIZON = 200  # samples: 20 s at the paper's Ts; beyond it the QP's memory grows past what a fleet can spend
MAX_WEIGHT = 1e6  # the weights' range: wider only loses the QP's conditioning


@dataclass(frozen=True)
class MpcSettings:
    """What both ND-MPC laws share. Speeds in m/s, accelerations in m/s^2, Ts in s.

    Ranges (checked at load): horizon 1..200; weights 0..1e6; ts_s (0, 5] s; v_max_m_s (0, 50]; a_max_m_s2
    (0, 100]; velocity_lag_s 0..10 s; the gains as below.

    horizon: p, the samples of Ts the prediction looks ahead. rho_x, rho_y: eq. (21)'s weights on
    the formation error (1/m^2). mu: eq. (21)'s weight on the command, taken as a velocity (s^2/m^2),
    so a weight means the same at any Ts. input_penalty: "absolute" is eq. (21)'s mu ||u_i||^2;
    "leader_relative" penalises mu ||u_i - u_j||^2, the follower's move relative to its leader's
    plan, which removes the steady lag that mu causes in transits. ts_s: the agent's period.
    v_max_m_s: eq. (16)'s bound on the commanded speed per axis. a_max_m_s2: eq. (17)'s bound on
    its change per axis.

    velocity_lag_s: the time constant tau (s) of the vehicle's response to a velocity command,
    modelled as first order in the prediction: v_{k+1} = a v_k + (1 - a) c_k, a = exp(-Ts / tau),
    starting from the vehicle's measured velocity. 0 is the paper's pure model (eq. 13 / eq. 4:
    every move happens at once). tests/formation/test_formation_lag.py identifies it on this project's
    autopilot; set it to what your vehicle does (a PX4 vehicle: MPC_XY_VEL_P_ACC and the jerk
    limit set it).

    bias_gain: offset-free MPC. Each tick the agent compares the velocity its vehicle reports
    with the one its model predicted and moves a velocity bias b (m/s, shared frame) by this
    share of the difference; the prediction then carries b (wind, a heavier vehicle, a velocity
    loop that does not quite reach its setpoint), so a steady disturbance leaves no steady
    formation error. 0 turns it off (the paper's model).

    min_separation_m: the distance (m) vehicles must keep from each other: the separation law keeps it
    (formation.separation_mpc) and the analysis of every flight counts the pairs that came closer.

    leader_filter_gain: the share of a leader's measured state a follower blends into where the
    leader's plan took it, each message (1: the measurement as it is; formation.agent.LeaderObserver).

    solver: the QP solver CasADi calls (qpOASES prints its licence banner whenever one is built).
    """

    model: ClassVar[str]  # the law's name in a scenario's mpc.model (mavfleet.formation.laws)
    follower_frame: ClassVar[bool] = False  # whether the offset d is set in the follower's frame (eq. 7)

    horizon: int = 20
    rho_x: float = 3.8
    rho_y: float = 3.8
    mu: float = 0.1
    input_penalty: str = "absolute"
    ts_s: float = 0.1
    v_max_m_s: float = 3.0
    a_max_m_s2: float = 2.0
    velocity_lag_s: float = 0.5
    bias_gain: float = 0.1
    leader_filter_gain: float = 0.2
    min_separation_m: float = 1.0
    solver: str = "daqp"

    def __post_init__(self) -> None:
        if self.input_penalty not in INPUT_PENALTIES:
            raise ValueError(f"mpc.input_penalty = {self.input_penalty!r}: must be one of {', '.join(INPUT_PENALTIES)}")
        check_range("mpc.horizon", self.horizon, 1, MAX_HORIZON, "samples", integer=True)
        for name in self._weights():
            check_range(f"mpc.{name}", getattr(self, name), 0, MAX_WEIGHT)
        if self.rho_x + self.rho_y + self.mu <= 0:
            raise ValueError("mpc.rho_x, mpc.rho_y, mpc.mu: cannot all be 0")
        for name, (hi, unit) in self._bounds().items():
            check_range(f"mpc.{name}", getattr(self, name), 0, hi, unit, open_low=True)
        check_range("mpc.velocity_lag_s", self.velocity_lag_s, 0, 10, "s")
        check_range("mpc.bias_gain", self.bias_gain, 0, 1)
        check_range("mpc.leader_filter_gain", self.leader_filter_gain, 0, 1, "(1: the measurement as it is)",
                    open_low=True)  # fmt: skip
        if self.solver not in SOLVERS:
            raise ValueError(f"mpc.solver = {self.solver!r}: must be {', '.join(SOLVERS[:-1])} or {SOLVERS[-1]}")

    def _weights(self) -> tuple[str, ...]:
        """The fields that are weights (>= 0)."""
        return ("rho_x", "rho_y", "mu")

    def _bounds(self) -> dict[str, tuple[float, str]]:
        """The fields that are bounds or periods (> 0): each one's largest value and unit."""
        return {"ts_s": (5.0, "s"), "v_max_m_s": (50.0, "m/s"), "a_max_m_s2": (100.0, "m/s^2"),
                "min_separation_m": (100.0, "m")}  # fmt: skip

    @property
    def du_max_m(self) -> float:
        """Eq. (17): the largest change of a per-Ts displacement between two steps (m)."""
        return self.a_max_m_s2 * self.ts_s**2

    @property
    def u_max_m(self) -> float:
        """Eq. (16): the largest displacement in one Ts along an axis (m)."""
        return self.v_max_m_s * self.ts_s

    @property
    def lag_pole(self) -> float:
        """a = exp(-Ts / tau): the share of the velocity that remains after one Ts (0 without lag)."""
        return math.exp(-self.ts_s / self.velocity_lag_s) if self.velocity_lag_s > 0 else 0.0

    def predicted_moves(self, commands_m: Sequence[Any], v0_m_s: Any) -> list[Any]:
        """Displacements per Ts (m) that commands (per-Ts displacements c Ts, m) produce from velocity v0 (m/s),
        with the settings' lag (lag_moves)."""
        return lag_moves(commands_m, v0_m_s, self.lag_pole, self.velocity_lag_s, self.ts_s)


def lag_moves(commands_m: Sequence[Any], v0_m_s: Any, a: Any, tau_s: Any, ts_s: float) -> list[Any]:
    """Displacements per Ts (m) that commands (per-Ts displacements c Ts, m) produce from velocity v0 (m/s)
    through a first-order response of time constant tau_s and pole a = exp(-Ts / tau).

    Exact for the first-order response: over one Ts the vehicle moves c Ts + (v - c) tau (1 - a).
    Works on numbers, numpy arrays and CasADi symbols alike (one axis or a vector per step; a and tau
    may be vectors, one per axis).
    """
    v = v0_m_s
    out = []
    for c in commands_m:
        c_v = c / ts_s
        out.append(c + (v - c_v) * tau_s * (1 - a))
        v = a * v + (1 - a) * c_v
    return out


@dataclass(frozen=True)
class HolonomicMpcSettings(MpcSettings):
    """The holonomic law (eq. 13: the quadrotor in the horizontal plane, a QP).

    identify_response: identify the vehicle's velocity response online (a first-order lag and a gain per
    axis, from the commands sent and the velocities measured: formation.velocity_response) and predict
    with it once the estimate holds; velocity_lag_s is the prior until then. identify_min_samples: the
    informative ticks per axis before the estimate is used.
    """

    model: ClassVar[str] = "holonomic"

    identify_response: bool = False
    identify_min_samples: int = 100

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.identify_response, bool):
            raise ValueError(f"mpc.identify_response = {self.identify_response!r}: must be true or false")
        check_range("mpc.identify_min_samples", self.identify_min_samples, 10, 100_000, "ticks", integer=True)


@dataclass(frozen=True)
class UnicycleMpcSettings(MpcSettings):
    """The unicycle law (eqs. 3-12: configuration [x, y, theta], inputs [v, omega], one Gauss-Newton
    real-time iteration per tick). The offset d is set in the follower's frame (eq. 7).

    rho_theta: the weight of eq. (19)'s sin(theta/2) heading term. w_max_rad_s: the turn-rate bound
    (rad/s). alpha_max_rad_s2: the turn-acceleration bound (rad/s^2).
    """

    model: ClassVar[str] = "unicycle"
    follower_frame: ClassVar[bool] = True

    rho_theta: float = 0.5
    w_max_rad_s: float = 1.5
    alpha_max_rad_s2: float = 3.0

    def _weights(self) -> tuple[str, ...]:
        return (*super()._weights(), "rho_theta")

    def _bounds(self) -> dict[str, tuple[float, str]]:
        return {**super()._bounds(), "w_max_rad_s": (20.0, "rad/s"), "alpha_max_rad_s2": (100.0, "rad/s^2")}
