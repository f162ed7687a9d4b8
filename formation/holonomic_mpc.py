"""The follower's MPC for the holonomic formation model of Benini et al. (2012), eq. (13).

Agent i follows leader j. With the formation vector d = q_j - q_i (horizontal, NED, m) and
u = the displacement each vehicle makes in one sample time Ts (m), eq. (13) reads

    d_{k+1} = d_k - u_i,k + u_j,k.

The decision variables are the velocity commands, as per-Ts displacements c_k Ts (m). With
mpc.velocity_lag_s = tau > 0 the vehicle's move u_i,k follows them through a first-order
velocity response from its measured velocity (MpcSettings.predicted_moves); with tau = 0 the move
is the command itself, the paper's eq. (13) exactly. The agent starts every solve from its
measured formation vector and velocity, so the loop is closed on what the vehicles did.

Over the horizon p the agent knows only its own state, the leader's state and the leader's
previous optimal plan u_j*(.|k-1); it minimises eq. (21),

    sum_{h=1..p} ||d_{k+h|k} - d_ref||^2_rho + mu ||u_i,k+h-1 / Ts||^2,

(mu weighs the move as a velocity, m/s, so that a weight means the same at any Ts),

(u_i the commanded move), subject to eq. (16) on the commands (|c Ts| <= v_max Ts per axis)
and eq. (17) on their increments (<= a_max Ts^2 per axis). The problem is a small QP, built once
with CasADi and wrapped in one Function with a single packed input, solved warm every tick.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mavfleet.formation.mpc_settings import MpcSettings, lag_moves
from mavfleet.formation.plan_keeper import PlanKeeper

N_PAR = 10  # d, d_ref, u_prev, v0, velocity bias; then the leader plan (2p)
N_RESPONSE = 6  # with an identified response: the pole a, the lag tau (s) and the gain, per axis
ZERO2 = np.zeros(2)


class HolonomicMpc:
    """One agent's solver: build once, then solve(d, d_ref, leader_plan, u_prev) every tick.

    The packed parameter vector is [d (2), d_ref (2), u_prev (2), v0 (2), bias (2), leader plan (2p)]:
    the measured formation vector (m), its reference, the last command (m per Ts), the vehicle's
    measured horizontal velocity (m/s), the velocity it gets beyond its command (m/s, see
    MpcSettings.bias_gain) and the leader's predicted moves.
    """

    def __init__(self, cfg: MpcSettings, extra_par: int = 0, extra_x: int = 0) -> None:
        """extra_par, extra_x: the parameters and decision variables a subclass's `_extend` adds after these."""
        self.cfg = cfg
        self.extra_x = extra_x
        self.identified = bool(getattr(cfg, "identify_response", False))
        n_response = N_RESPONSE if self.identified else 0
        p = cfg.horizon
        x = ca.SX.sym("u", 2 * p + extra_x)  # [cx_0, cy_0, cx_1, cy_1, ...] commands, displacements per Ts
        u = x[: 2 * p] if extra_x else x
        par = ca.SX.sym("par", N_PAR + 2 * p + n_response + extra_par)
        d0, d_ref, u_prev, v0, bias = par[0:2], par[2:4], par[4:6], par[6:8], par[8:10]
        u_lead = par[N_PAR : N_PAR + 2 * p] if extra_par or n_response else par[N_PAR:]
        relative = cfg.input_penalty == "leader_relative"
        commands = [u[2 * h : 2 * h + 2] for h in range(p)]
        if self.identified:  # the vehicle reaches gain x its command, through its own lag, per axis
            r = par[N_PAR + 2 * p : N_PAR + 2 * p + N_RESPONSE]
            pole, tau, gain = r[0:2], r[2:4], r[4:6]
            moves = lag_moves([c * gain + bias * cfg.ts_s for c in commands], v0, pole, tau, cfg.ts_s)
        else:
            moves = cfg.predicted_moves([c + bias * cfg.ts_s for c in commands], v0)
        cost = 0
        d = d0
        for h in range(p):
            ui = commands[h]
            d = d - moves[h] + u_lead[2 * h : 2 * h + 2]
            e = d - d_ref
            move = ui - u_lead[2 * h : 2 * h + 2] if relative else ui
            cost += cfg.rho_x * e[0] ** 2 + cfg.rho_y * e[1] ** 2 + cfg.mu * ca.sumsqr(move) / cfg.ts_s**2
        # increments: u_0 - u_prev, u_h - u_{h-1}
        incr = ca.vertcat(u[0:2] - u_prev, *(u[2 * h : 2 * h + 2] - u[2 * h - 2 : 2 * h] for h in range(1, p)))
        du, umax = cfg.du_max_m, cfg.u_max_m
        cost, g, lbg, ubg, lbx, ubx = self._extend(x, par[N_PAR + 2 * p + n_response :], moves, cost, incr)
        qp = {"x": x, "p": par, "f": cost, "g": g}
        opts = {"printLevel": "none", "print_time": False} if cfg.solver == "qpoases" else {"print_time": False}
        if cfg.solver == "osqp":
            opts = {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9}, "print_time": False}
        opts["error_on_fail"] = False
        self._qp = ca.qpsol(f"mpc_{cfg.solver}", cfg.solver, qp, opts)
        n_par = N_PAR + 2 * p + n_response + extra_par
        packed = ca.MX.sym("packed", n_par + 2 * p + extra_x)  # parameters, then the warm start
        sol = self._qp(x0=packed[n_par:], p=packed[:n_par], lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        commands_out = sol["x"][: 2 * p] if extra_x else sol["x"]
        self.function = ca.Function("holonomic_mpc", [packed], [commands_out, sol["f"]], ["packed"], ["u", "cost"])
        self.packed: np.ndarray | None = None  # the last packed input solve() passed to the Function
        self.plans = PlanKeeper(p, (umax, umax), (du, du))

    def _extend(self, x, extra_par, moves, cost, incr):
        """The QP's cost, constraints g (bounds lbg, ubg) and bounds on x: eq. (17) on the increments and
        eq. (16) on the commands here; a subclass adds its own (formation.separation_mpc)."""
        du, umax = self.cfg.du_max_m, self.cfg.u_max_m
        return cost, incr, -du, du, -umax, umax

    @property
    def failures(self) -> int:
        return self.plans.failures

    def solve(
        self,
        d: np.ndarray,
        d_ref: np.ndarray,
        leader_plan: np.ndarray,
        u_prev: np.ndarray,
        v0: np.ndarray = ZERO2,
        bias: np.ndarray = ZERO2,
        extra: np.ndarray | None = None,
        response: np.ndarray | None = None,
    ) -> np.ndarray:
        """The optimal command plan (p x 2, m per Ts); its first command is what the agent applies.

        v0 is the vehicle's measured horizontal velocity (m/s), the lag model's initial state. A
        failed or non-finite solve falls back to the previous plan shifted by one step. `extra`: the
        parameters a subclass's constraints take; `response`: the identified response (pole, tau s, gain;
        per axis), when the settings identify it.
        """
        parts = [d, d_ref, u_prev, v0, bias, np.asarray(leader_plan).reshape(-1)]
        if self.identified:
            parts.append(np.asarray(response, dtype=float).reshape(-1))
        if extra is not None:
            parts += [extra, self.plans.warm, np.zeros(self.extra_x)]
        else:
            parts.append(self.plans.warm)
        packed = np.concatenate(parts)
        self.packed = packed  # the last input, for benchmarks timing the bare Function
        return self.plans.accept(np.asarray(self.function(packed)[0]), u_prev)

    def predicted_moves(
        self, plan: np.ndarray, v0: np.ndarray, bias: np.ndarray = ZERO2, response: np.ndarray | None = None
    ) -> np.ndarray:
        """The vehicle's moves (p x 2, m per Ts) under a command plan from velocity v0: what it publishes."""
        if response is not None:  # (pole, tau, gain) per axis
            ts = self.cfg.ts_s
            pole, tau, gain = np.asarray(response, dtype=float).reshape(3, 2)
            plan = np.asarray(plan, dtype=float)
            return np.column_stack([
                lag_moves([c * gain[i] + bias[i] * ts for c in plan[:, i].tolist()], float(v0[i]), pole[i], tau[i], ts)
                for i in range(2)
            ])  # fmt: skip
        # axis by axis on Python floats: the same operations as on the 2-vectors, bit for bit, and much faster
        # (numpy's cost per operation dominates on so small an array)
        ts = self.cfg.ts_s
        plan = np.asarray(plan, dtype=float)
        bias, v0 = np.asarray(bias, dtype=float).tolist(), np.asarray(v0, dtype=float).tolist()
        axes = zip(plan.T.tolist(), bias, v0, strict=True)
        return np.column_stack([self.cfg.predicted_moves([c + b * ts for c in cs], v) for cs, b, v in axes])
