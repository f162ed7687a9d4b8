"""The paper's Table 2/3 grid: one lockstep run of a scenario per (h, rho, mu), in parallel processes."""

from __future__ import annotations

import itertools
import multiprocessing as mp
from collections.abc import Iterator

from mavfleet.formation.mpc_config import MpcConfig
from mavfleet.formation.scenario import Scenario, with_mpc
from mavfleet.logs.analysis import FollowerResult
from mavfleet.tools.formation_run import run_lockstep


def _one(scenario: Scenario) -> tuple[MpcConfig, list[FollowerResult]]:
    result = run_lockstep(scenario)
    return scenario.mpc, [f for f in result.followers if f.leader != 0]


def run_grid(
    base: Scenario, rhos: list[float], mus: list[float], horizons: list[int], jobs: int = 1
) -> Iterator[tuple[int, MpcConfig, list[FollowerResult]]]:
    """Yields (simulation number, settings, follower rows) in the paper's order: h, then rho, then mu."""
    grid = [with_mpc(base, horizon=h, rho_x=r, rho_y=r, mu=m) for h, r, m in itertools.product(horizons, rhos, mus)]
    if jobs <= 1:
        for n, s in enumerate(grid, start=1):
            yield (n, *_one(s))
        return
    with mp.get_context("spawn").Pool(min(jobs, len(grid))) as pool:
        for n, (cfg, rows) in enumerate(pool.imap(_one, grid), start=1):
            yield n, cfg, rows
