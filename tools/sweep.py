"""The paper's Table 2/3 grid: one lockstep run of a scenario per (h, rho, mu) and seed, in parallel processes."""

from __future__ import annotations

import itertools
import multiprocessing as mp
import signal
from collections.abc import Iterator
from dataclasses import replace

from mavfleet.formation.mpc_config import MpcConfig
from mavfleet.formation.scenario import Scenario, with_mpc
from mavfleet.logs.analysis import FollowerResult
from mavfleet.tools.formation_run import run_lockstep


def _one(scenario: Scenario) -> tuple[MpcConfig, int, list[FollowerResult]]:
    result = run_lockstep(scenario)
    return scenario.mpc, scenario.sim.seed, [f for f in result.followers if f.leader != 0]


def ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which ends the run with one line (no trace from each child)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_grid(
    base: Scenario,
    rhos: list[float],
    mus: list[float],
    horizons: list[int],
    jobs: int = 1,
    seeds: list[int] | None = None,
) -> Iterator[tuple[int, MpcConfig, int, list[FollowerResult]]]:
    """Yields (simulation number, settings, seed, follower rows) in the paper's order: h, then rho, then mu,
    each point for every seed (default: the scenario's own)."""
    seeds = seeds or [base.sim.seed]
    points = itertools.product(horizons, rhos, mus)
    grid = [
        replace(with_mpc(base, horizon=h, rho_x=r, rho_y=r, mu=m), sim=replace(base.sim, seed=s))
        for h, r, m in points
        for s in seeds
    ]
    numbers = [1 + i // len(seeds) for i in range(len(grid))]
    if jobs <= 1:
        for n, s in zip(numbers, grid, strict=True):
            yield (n, *_one(s))
        return
    with mp.get_context("spawn").Pool(min(jobs, len(grid)), initializer=ignore_sigint) as pool:
        for n, (cfg, seed, rows) in zip(numbers, pool.imap(_one, grid), strict=True):
            yield n, cfg, seed, rows
