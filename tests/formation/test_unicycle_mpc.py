"""The unicycle agent (eqs. 3-12): one Gauss-Newton RTI per tick on a CasADi conic."""

from __future__ import annotations

import numpy as np

from mavfleet.formation.mpc_settings import UnicycleMpcSettings
from mavfleet.formation.unicycle_mpc import UnicycleMpc


def unicycle_step(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    return q + np.array([np.cos(q[2]) * u[0], np.sin(q[2]) * u[0], u[1]])


def follower_frame(own: np.ndarray, lead: np.ndarray) -> np.ndarray:
    """Eq. (7): T(theta_i) (q_j - q_i), the leader seen from the follower."""
    c, s = np.cos(own[2]), np.sin(own[2])
    d = lead - own
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])


def test_follower_takes_its_place_behind_a_turning_leader_within_the_bounds() -> None:
    cfg = UnicycleMpcSettings(horizon=20, velocity_lag_s=0.0)  # eq. (4): the test integrates it
    mpc = UnicycleMpc(cfg)
    own, lead, u_prev = np.array([0.0, 0.0, 0.0]), np.array([4.0, 1.0, 0.0]), np.zeros(2)
    lead_plan = np.tile([1.0 * cfg.ts_s, 0.2 * cfg.ts_s], (cfg.horizon, 1))  # 1 m/s, turning at 0.2 rad/s
    moves = []
    for _ in range(300):
        plan = mpc.solve(own, lead, [2.0, 0.0, 0.0], lead_plan, u_prev)
        moves.append(plan[0])
        own, lead, u_prev = unicycle_step(own, plan[0]), unicycle_step(lead, lead_plan[0]), plan[0]
    d = follower_frame(own, lead)
    assert np.allclose(d[:2], [2.0, 0.0], atol=0.05), d  # the leader 2 m straight ahead
    # on the leader's 5 m circle a point 2 m behind along the chord heads 2 asin(1/5) less than the leader
    assert abs(d[2] - 2 * np.arcsin(1 / 5)) < 0.05, d
    moves = np.array(moves)
    assert np.abs(moves[:, 0]).max() <= cfg.v_max_m_s * cfg.ts_s + 1e-6
    assert np.abs(moves[:, 1]).max() <= cfg.w_max_rad_s * cfg.ts_s + 1e-6
    assert np.abs(np.diff(moves[:, 0])).max() <= cfg.a_max_m_s2 * cfg.ts_s**2 + 1e-6
    assert mpc.failures == 0


def test_sign_convention_a_leader_ahead_pulls_the_follower_forward() -> None:
    mpc = UnicycleMpc(UnicycleMpcSettings(horizon=10))
    plan = mpc.solve([0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [2.0, 0.0, 0.0], np.zeros((10, 2)), np.zeros(2))
    assert plan[0, 0] > 0  # drives forward, towards the leader 3 m too far ahead
    plan = UnicycleMpc(UnicycleMpcSettings(horizon=10)).solve(
        [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], np.zeros((10, 2)), np.zeros(2)
    )
    assert plan[0, 0] < 0  # too close: backs off
