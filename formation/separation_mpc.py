"""The separation-aware ND-MPC: the holonomic law (eq. 13) with keep-out constraints between vehicles.

Each tick the agent predicts where its nearest `max_neighbours` neighbours will be over the horizon
from what they published (their state brought to now along their plan by the message's age, then
their plan; a neighbour without a plan keeps its velocity), and asks that its own predicted
positions p_i(h) stay min_separation_m from each of them. The constraint ||p_i - p_j|| >= r is not
convex; it is linearised about where the agent's previous plan puts it (a tangent half-plane, which
still keeps it out of the disc):

    n_jh . (p_i(h) - p_j(h)) + s_j >= r,   n_jh = R(-pass_on_right_deg) unit(pbar_i(h) - p_j(h)),

with one slack s_j >= 0 per neighbour, weighed by slack_weight in the cost, so the QP stays
feasible when no plan can keep the distance (the slack then says by how much). Turning the normal
to the agent's right by pass_on_right_deg is the right-hand rule: two vehicles that meet head on
both sidestep to their right and pass, rather than stop nose to nose on a symmetric constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import numpy as np

from mavfleet.formation.holonomic_mpc import HolonomicMpc
from mavfleet.formation.law import Command, MeasuredState, Neighbour, pad_plan
from mavfleet.formation.mpc_laws import HolonomicMpcLaw
from mavfleet.formation.mpc_settings import HolonomicMpcSettings
from mavfleet.formation.reference import Reference
from mavfleet.logs.spec_checks import is_number

INACTIVE = -1e3  # the bound of a constraint slot no neighbour fills (m): always met


@dataclass(frozen=True)
class SeparationMpcSettings(HolonomicMpcSettings):
    """The holonomic law's settings (min_separation_m: the distance kept from every neighbour, m), and:
    max_neighbours, how many of the nearest are constrained; slack_weight, the cost of each metre the
    distance is short (1/m^2, against rho's 1/m^2 on the formation error); pass_on_right_deg, the turn
    of the keep-out normal to the agent's right (deg, 0: the plain tangent)."""

    model: ClassVar[str] = "separation"

    max_neighbours: int = 4
    slack_weight: float = 1e4
    pass_on_right_deg: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        v = self.slack_weight
        if not (is_number(v) and v > 0):
            raise ValueError(f"mpc.slack_weight = {v!r}: must be a finite number > 0 (1/m^2)")
        k = self.max_neighbours
        if not isinstance(k, int) or isinstance(k, bool) or not 1 <= k <= 16:
            raise ValueError(f"mpc.max_neighbours = {k!r}: must be an integer in 1..16")
        a = self.pass_on_right_deg
        if not (is_number(a) and 0 <= a < 90):
            raise ValueError(f"mpc.pass_on_right_deg = {a!r}: must be in [0, 90) degrees")


class SeparationMpc(HolonomicMpc):
    """The holonomic QP with a slack per neighbour and a keep-out row per neighbour and horizon step.

    Extra parameters, per neighbour slot j and step h: the normal n_jh (2) and the bound
    r + n_jh . p_j(h) (1), positions relative to the vehicle's own now (m).
    """

    def __init__(self, cfg: SeparationMpcSettings) -> None:
        self.k = cfg.max_neighbours
        super().__init__(cfg, extra_par=3 * cfg.horizon * self.k, extra_x=self.k)

    def _extend(self, x, extra_par, moves, cost, incr):
        cfg, p, k = self.cfg, self.cfg.horizon, self.k
        slack = x[2 * p :]
        positions, here = [], 0
        for move in moves:  # the vehicle's predicted positions, relative to now
            here = here + move
            positions.append(here)
        rows = []
        for j in range(k):
            for h in range(p):
                base = 3 * (j * p + h)
                n, bound = extra_par[base : base + 2], extra_par[base + 2]
                rows.append(ca.dot(n, positions[h]) + slack[j] - bound)
        cost = cost + cfg.slack_weight * ca.sumsqr(slack) + cfg.slack_weight * ca.sum1(slack)
        du, umax = cfg.du_max_m, cfg.u_max_m
        n_rows = len(rows)
        lbg = ca.vertcat(-du * ca.DM.ones(2 * p), ca.DM.zeros(n_rows))
        ubg = ca.vertcat(du * ca.DM.ones(2 * p), ca.inf * ca.DM.ones(n_rows))
        lbx = ca.vertcat(-umax * ca.DM.ones(2 * p), ca.DM.zeros(k))
        ubx = ca.vertcat(umax * ca.DM.ones(2 * p), ca.inf * ca.DM.ones(k))
        return cost, ca.vertcat(incr, *rows), lbg, ubg, lbx, ubx


class SeparationMpcLaw(HolonomicMpcLaw):
    """The holonomic ND-MPC that keeps min_separation_m from its nearest neighbours (module docstring)."""

    Settings = SeparationMpcSettings

    def __init__(self, agent, settings: SeparationMpcSettings) -> None:
        super().__init__(agent, settings)
        self._heard: dict[int, Neighbour] = {}
        self._last_plan = np.zeros((settings.horizon, 2))  # own predicted moves of the last tick
        turn = math.radians(settings.pass_on_right_deg)
        self._turn = np.array([[math.cos(turn), math.sin(turn)], [-math.sin(turn), math.cos(turn)]])  # R(-turn)

    def _build_solver(self) -> SeparationMpc:
        return SeparationMpc(self.settings)

    def step(
        self, t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour], reference: Reference | None
    ) -> Command:
        self._heard = neighbours
        command = super().step(t_s, own, neighbours, reference)
        self._last_plan = np.asarray(command.plan)
        return command

    def _extra(self, own: MeasuredState) -> np.ndarray:
        """Each constrained neighbour's normals and bounds over the horizon (SeparationMpc's parameters)."""
        s, p = self.settings, self.horizon
        here = np.array([own.x_m, own.y_m])
        own_path = np.cumsum(pad_plan(self._last_plan[1:], p), axis=0)  # where the last plan puts it, from now
        paths = []
        for n in self._heard.values():
            state, plan = self._leader_now(n)
            start = np.array(state[:2]) - here
            if len(plan):
                moves = pad_plan(plan, p)
            else:
                moves = np.tile([n.state.vx_m_s * self.ts_s, n.state.vy_m_s * self.ts_s], (p, 1))
            paths.append((float(np.hypot(*start)), start + np.cumsum(moves, axis=0)))
        paths.sort(key=lambda d_path: d_path[0])
        extra = np.zeros((self.solver.k, p, 3))
        extra[:, :, 2] = INACTIVE
        for j, (_, path) in enumerate(paths[: self.solver.k]):
            away = own_path - path
            norm = np.hypot(away[:, 0], away[:, 1])
            unit = np.where(norm[:, None] > 1e-6, away / np.maximum(norm, 1e-6)[:, None], [[1.0, 0.0]])
            normals = unit @ self._turn.T
            extra[j, :, :2] = normals
            extra[j, :, 2] = s.min_separation_m + np.sum(normals * path, axis=1)
        return extra.reshape(-1)
