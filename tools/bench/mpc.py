"""MPC solve times per tick (both models, p = 10 and 20) and the lockstep paper run's wall time.

    python -m tools.bench.mpc [--runs 1]

Medians and p99 over warm solves closing a formation error while the leader transits.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formation.holonomic_mpc import HolonomicMpc
from formation.mpc_config import MpcConfig
from formation.scenario import load_scenario
from formation.unicycle_mpc import UnicycleMpc
from tools.lockstep import run_lockstep


def solve_times(model: str, horizon: int, n: int = 400) -> np.ndarray:
    cfg = MpcConfig(model=model, horizon=horizon)
    solver = HolonomicMpc(cfg) if model == "holonomic" else UnicycleMpc(cfg)
    times = []
    own, lead, u_prev = np.array([0.0, 0.0, 0.0]), np.array([4.0, 1.0, 0.0]), np.zeros(2)
    plan = np.tile([0.1, 0.0], (horizon, 1))
    for _ in range(n):
        t0 = time.perf_counter()
        if model == "holonomic":
            p = solver.solve(lead[:2] - own[:2], np.array([2.0, 2.0]), plan, u_prev)
            own[:2] += p[0]
        else:
            p = solver.solve(own, lead, [2.0, 0.0, 0.0], plan, u_prev)
            own += [np.cos(own[2]) * p[0, 0], np.sin(own[2]) * p[0, 0], p[0, 1]]
        times.append(time.perf_counter() - t0)
        lead[0] += 0.1
        u_prev = p[0]
    return np.asarray(times[20:]) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1, help="lockstep paper runs (median wall time)")
    args = ap.parse_args()
    for model in ("holonomic", "unicycle"):
        for h in (10, 20):
            t = solve_times(model, h)
            print(f"{model:9s} p={h:2d}: median {np.median(t):.3f} ms  p99 {np.percentile(t, 99):.3f} ms")
    walls = []
    for _ in range(args.runs):
        r = run_lockstep(load_scenario("paper"))
        walls.append(r.wall_s)
    w = float(np.median(walls))
    print(f"paper run (180 s mission, {r.sim_s:.0f} s simulated): {w:.1f} s wall, {r.sim_s / w:.1f}x real time")


if __name__ == "__main__":
    main()
