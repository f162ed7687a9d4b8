"""The holonomic ND-MPC of eq. (13) with real CasADi QP solves."""

from __future__ import annotations

import numpy as np
import pytest

from mavfleet.formation.holonomic_mpc import HolonomicMpc
from mavfleet.formation.mpc_settings import HolonomicMpcSettings
from mavfleet.formation.plan_keeper import shift


def step(d: np.ndarray, u_i: np.ndarray, u_j: np.ndarray) -> np.ndarray:
    """Eq. (13) with d = q_j - q_i."""
    return d - u_i + u_j


def test_sign_convention_of_eq13() -> None:
    q_i, q_j = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    u_i, u_j = np.array([0.3, -0.1]), np.array([0.1, 0.2])
    d = q_j - q_i
    assert np.allclose(step(d, u_i, u_j), (q_j + u_j) - (q_i + u_i))


@pytest.mark.parametrize("solver", ["qpoases", "daqp"])
def test_follower_closes_on_the_formation_within_its_bounds(solver: str) -> None:
    cfg = HolonomicMpcSettings(horizon=20, ts_s=0.1, v_max_m_s=3.0, a_max_m_s2=3.0, solver=solver, velocity_lag_s=0.0)
    mpc = HolonomicMpc(cfg)
    d_ref = np.array([2.0, 2.0])
    d = np.array([6.0, -1.0])  # far from the formation
    leader = np.tile([0.1, 0.0], cfg.horizon)  # leader flying north at 1 m/s
    u_prev = np.zeros(2)
    for _ in range(150):
        plan = mpc.solve(d, d_ref, leader, u_prev)
        assert np.abs(plan).max() <= cfg.v_max_m_s * cfg.ts_s + 1e-6  # eq. (16)
        increments = np.diff(np.vstack([u_prev, plan]), axis=0)
        assert np.abs(increments).max() <= cfg.a_max_m_s2 * cfg.ts_s**2 + 1e-6  # eq. (17)
        u_prev = plan[0]
        d = step(d, plan[0], leader[:2])
    assert np.allclose(d, d_ref, atol=1e-3)
    assert mpc.failures == 0


def test_higher_rho_tracks_tighter_and_higher_mu_looser() -> None:
    """The paper's trends (Table 3): error falls as rho rises and rises with mu."""

    def rms_error(rho: float, mu: float) -> float:
        cfg = HolonomicMpcSettings(horizon=10, rho_x=rho, rho_y=rho, mu=mu, a_max_m_s2=50.0, velocity_lag_s=0.0)
        mpc = HolonomicMpc(cfg)
        d, d_ref, u_prev = np.array([2.0, 2.0]), np.array([2.0, 2.0]), np.zeros(2)
        errors = []
        for k in range(80):  # the leader speeds up eastwards, then turns north
            lead = np.tile([0.0, 0.01 * min(k, 15)] if k < 40 else [0.1, 0.0], cfg.horizon)
            plan = mpc.solve(d, d_ref, lead, u_prev)
            u_prev = plan[0]
            d = step(d, plan[0], lead[:2])
            errors.append(float(np.linalg.norm(d - d_ref)))
        return float(np.sqrt(np.mean(np.square(errors))))

    assert rms_error(3.8, 0.1) < rms_error(1.5, 0.1) < rms_error(0.5, 0.1)
    assert rms_error(3.8, 0.5) > rms_error(3.8, 0.1)


def test_warm_start_is_the_shifted_plan() -> None:
    plan = np.arange(8.0)
    assert np.array_equal(shift(plan), [2, 3, 4, 5, 6, 7, 6, 7])


def test_bad_settings_name_the_key() -> None:
    with pytest.raises(ValueError, match="mpc.horizon = 0: must be an integer in \\[1, 200\\]"):
        HolonomicMpcSettings(horizon=0)
    with pytest.raises(ValueError, match="mpc.v_max_m_s"):
        HolonomicMpcSettings(v_max_m_s=-1.0)


def test_an_unusable_solution_falls_back_to_the_shifted_plan() -> None:
    from mavfleet.formation.plan_keeper import PlanKeeper

    keeper = PlanKeeper(3, (1.0, 1.0), (0.5, 0.5))
    good = keeper.accept(np.array([0.1, 0.0, 0.2, 0.0, 0.3, 0.0]), np.zeros(2))
    assert good.shape == (3, 2) and keeper.failures == 0
    for bad in (np.full(6, np.nan), np.array([2.0, 0, 0, 0, 0, 0]), np.array([0.1, 0, 0.9, 0, 0.9, 0])):
        plan = keeper.accept(bad, np.zeros(2))  # NaN, beyond eq. (16), a jump beyond eq. (17)
    assert keeper.failures == 3
    assert np.allclose(plan[:, 0], [0.3, 0.3, 0.3])  # shifted three times, last move repeated


@pytest.mark.parametrize("lag_s", [0.0, 0.5])
def test_the_published_moves_are_the_lag_model_of_the_plan_bit_for_bit(lag_s: float) -> None:
    """predicted_moves runs the model axis by axis on floats; it must give what the model gives on the 2-vectors
    (the QP's own prediction, and what a follower reads as its leader's plan), to the last bit."""
    cfg = HolonomicMpcSettings(velocity_lag_s=lag_s)
    mpc = HolonomicMpc(cfg)
    rng = np.random.default_rng(4)
    for _ in range(200):
        plan, v0, bias = rng.normal(0, 0.3, (cfg.horizon, 2)), rng.normal(0, 2, 2), rng.normal(0, 0.2, 2)
        on_vectors = np.asarray(cfg.predicted_moves([c + bias * cfg.ts_s for c in plan], v0))
        moves = mpc.predicted_moves(plan, v0, bias)
        assert moves.shape == (cfg.horizon, 2)
        assert moves.tobytes() == on_vectors.tobytes()
