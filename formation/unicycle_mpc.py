"""The follower's MPC for the general unicycle error model of Benini et al. (2012), eqs. (3)-(12).

Configuration q = [x, y, theta] (NED m, rad), inputs per sample u = [v Ts, omega Ts] (m, rad),
discrete model q_{k+1} = q_k + H(q_k) u_k with H = [[cos theta, 0], [sin theta, 0], [0, 1]].
The formation vector is the leader's configuration seen from the follower, eq. (7):
d = T(theta_i) (q_j - q_i) with the rotation operator T(alpha) of eq. (6), and the cost is
eq. (21) with the heading term of eq. (19):

    sum_h rho_x (d_x - xbar)^2 + rho_y (d_y - ybar)^2 + rho_theta sin^2((d_theta - thetabar) / 2) + mu ||u / Ts||^2

subject to eqs. (16)-(17) on v, omega and their increments. The leader is predicted over the
horizon with its previous optimal plan. With mpc.velocity_lag_s = tau > 0 the follower's forward
move follows its speed command through a first-order response from its measured speed
(MpcSettings.predicted_moves); tau = 0 is eq. (4) exactly. Each tick runs one Gauss-Newton real-time iteration
(RTI): the residuals are linearised at the shifted previous plan and the resulting QP is solved
by a CasADi `conic` (DAQP), all wrapped in one Function with a single packed input.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mavfleet.formation.mpc_settings import UnicycleMpcSettings
from mavfleet.formation.plan_keeper import PlanKeeper

N_PAR = 3 + 3 + 3 + 2 + 1  # own q, leader q, d_ref, u_prev, own forward speed; then the leader plan (2p)


def rotation(alpha):  # eq. (6), fixed-frame to rotated-frame coordinates
    c, s = ca.cos(alpha), ca.sin(alpha)
    return ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))


def step(q, u):  # eq. (4): q_{k+1} = q_k + H(q_k) u_k
    return q + ca.vertcat(ca.cos(q[2]) * u[0], ca.sin(q[2]) * u[0], u[1])


class UnicycleMpc:
    """One agent's RTI solver: build once, then solve(own, leader, d_ref, leader_plan, u_prev) each tick."""

    def __init__(self, cfg: UnicycleMpcSettings) -> None:
        self.cfg = cfg
        p = cfg.horizon
        u = ca.SX.sym("u", 2 * p)
        par = ca.SX.sym("par", N_PAR + 2 * p)
        qi, qj, d_ref, speed0, u_lead = par[0:3], par[3:6], par[6:9], par[11], par[N_PAR:]  # par[9:11] = u_prev
        forward = cfg.predicted_moves([u[2 * h] for h in range(p)], speed0)
        residuals = []
        for h in range(p):
            ui = u[2 * h : 2 * h + 2]
            qi = step(qi, ca.vertcat(forward[h], ui[1]))
            qj = step(qj, u_lead[2 * h : 2 * h + 2])
            d = rotation(qi[2]) @ (qj - qi)
            residuals += [
                np.sqrt(cfg.rho_x) * (d[0] - d_ref[0]),
                np.sqrt(cfg.rho_y) * (d[1] - d_ref[1]),
                np.sqrt(cfg.rho_theta) * ca.sin((d[2] - d_ref[2]) / 2),
                np.sqrt(cfg.mu) / cfg.ts_s * ui[0],  # mu weighs v (m/s) and omega (rad/s)
                np.sqrt(cfg.mu) / cfg.ts_s * ui[1],
            ]
        r = ca.vertcat(*residuals)
        jac = ca.jacobian(r, u)
        hess = jac.T @ jac + 1e-9 * ca.SX.eye(2 * p)  # Gauss-Newton Hessian, kept positive definite
        gn = ca.Function("gauss_newton", [u, par], [hess, jac.T @ r, ca.sumsqr(r)])
        diff = np.eye(2 * p) - np.eye(2 * p, k=-2)  # increments u_h - u_{h-1}; the first against u_prev
        qp = ca.conic("rti", "daqp", {"h": hess.sparsity(), "a": ca.DM(diff).sparsity()}, {"error_on_fail": False})
        umax = np.tile([cfg.u_max_m, cfg.w_max_rad_s * cfg.ts_s], p)
        dumax = np.tile([cfg.du_max_m, cfg.alpha_max_rad_s2 * cfg.ts_s**2], p)
        packed = ca.MX.sym("packed", N_PAR + 4 * p)
        mx_par, u0 = packed[: N_PAR + 2 * p], packed[N_PAR + 2 * p :]
        h_, g_, _ = gn(u0, mx_par)
        first = ca.vertcat(mx_par[9:11], ca.MX.zeros(2 * p - 2))  # u_prev enters the first increment
        incr0 = ca.DM(diff) @ u0 - first
        sol = qp(h=h_, g=g_, a=ca.DM(diff), lbx=-umax - u0, ubx=umax - u0, lba=-dumax - incr0, uba=dumax - incr0)
        u_new = u0 + sol["x"]
        _, _, cost = gn(u_new, mx_par)
        self.function = ca.Function("unicycle_rti", [packed], [u_new, cost], ["packed"], ["u", "cost"])
        self.packed: np.ndarray | None = None  # the last packed input solve() passed to the Function
        self.plans = PlanKeeper(
            p, (cfg.u_max_m, cfg.w_max_rad_s * cfg.ts_s), (cfg.du_max_m, cfg.alpha_max_rad_s2 * cfg.ts_s**2)
        )

    @property
    def failures(self) -> int:
        return self.plans.failures

    def solve(self, own, leader, d_ref, leader_plan, u_prev, speed0: float = 0.0) -> np.ndarray:
        """The command plan (p x 2: v Ts in m, omega Ts in rad) from the measured configuration and forward
        speed (m/s); a failed solve falls back to the shifted previous plan."""
        lead = np.asarray(leader_plan, dtype=float).reshape(-1)
        packed = np.concatenate([own, leader, d_ref, u_prev, [speed0], lead, self.plans.warm])
        self.packed = packed  # the last input, for benchmarks timing the bare Function
        return self.plans.accept(np.asarray(self.function(packed)[0]), u_prev)

    def predicted_moves(self, plan: np.ndarray, speed0: float) -> np.ndarray:
        """The moves (p x 2: forward m, turn rad per Ts) the vehicle makes under a command plan: what it publishes."""
        plan = np.asarray(plan)
        forward = self.cfg.predicted_moves(plan[:, 0].tolist(), float(speed0))  # floats: numpy scalars are slower
        return np.column_stack([forward, plan[:, 1]])
