"""The paper's grid (Tables 2-3) in lockstep: its trends must hold. Slow: 16 runs of the 180 s mission."""

from __future__ import annotations

import os
from itertools import pairwise

import numpy as np
import pytest

from mavfleet.tools.scenario import bundled_scenarios
from mavfleet.tools.sweep import PAPER_GRID, plan, run_campaign

PAPER = bundled_scenarios()["paper"]  # the installed, shipped file
FLOOR_M = 0.002  # below this, RMS differences are sensor noise, not the controller
ON_THE_FLOOR_M = 0.035  # V2's RMS when it only answers estimate noise (floor 0.024 m + the loop's 0.02 m)


SEEDS = [1, 2, 3]


@pytest.mark.slow
def test_paper_grid_trends_hold_in_closed_loop_over_seeds() -> None:
    """Tables 2-3: the error falls with rho, rises with mu, falls from h = 10 to 20 (median over three seeds)."""
    runs: dict[tuple[float, float, int], list[float]] = {}
    for row in run_campaign(plan(str(PAPER), [], PAPER_GRID, SEEDS), os.cpu_count() or 1):
        assert row["status"] == "ok", row
        point = (float(row["mpc.rho_x+mpc.rho_y"]), float(row["mpc.mu"]), int(row["mpc.horizon"]))
        runs.setdefault(point, []).append(max(row["V2_rms_x_m"], row["V2_rms_y_m"]))
    assert all(len(v) == len(SEEDS) for v in runs.values())
    rms = {k: float(np.median(v)) for k, v in runs.items()}
    for mu in (0.1, 0.5):
        for h in (10, 20):
            series = [rms[(rho, mu, h)] for rho in (0.5, 1.5, 3.5, 3.8)]
            assert all(b <= a + FLOOR_M for a, b in pairwise(series)), (mu, h, series)  # falls with rho
            assert series[0] > series[-1] + 2 * FLOOR_M  # and by more than noise (h = 20, mu = 0.1: 7 mm)
    for rho in (0.5, 1.5, 3.5, 3.8):
        for h in (10, 20):
            low, high = rms[(rho, 0.1, h)], rms[(rho, 0.5, h)]
            if max(low, high) < ON_THE_FLOOR_M:  # both on the estimate floor: mu only smooths the noise
                assert abs(high - low) <= 2 * FLOOR_M, (rho, h, low, high)  # measured: -2.1 mm at rho 3.8, h 20
            else:
                assert high >= low - FLOOR_M, (rho, h, low, high)  # rises with mu
        for mu in (0.1, 0.5):
            assert rms[(rho, mu, 20)] <= rms[(rho, mu, 10)] + FLOOR_M  # falls from h = 10 to 20
    assert rms[(0.5, 0.5, 20)] < rms[(0.5, 0.5, 10)] - 0.05


def test_sweep_flies_every_point_for_every_seed_and_prints_median_and_p95() -> None:
    import subprocess
    import sys
    from pathlib import Path

    short = Path(__file__).parents[1] / "scenarios" / "tiny.toml"
    args = ["sweep", str(short), "--rho", "3.8", "--mu", "0.1", "--horizon", "10", "--seeds", "1-2", "--jobs", "2"]
    done = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    rows = [line.split() for line in done.stdout.splitlines() if line.split()[:1] == ["1"] and " V2 " in line]
    assert [r[4] for r in rows] == ["1", "2", "med", "p95"]  # both seeds, then their statistics
    first, second, median = (np.asarray(r[6:], dtype=float) for r in rows[:3])
    assert np.allclose(median, (first + second) / 2, atol=1e-3)
    bad = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "sweep", str(short), "--seeds", "x"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "expected seeds like 1-10" in bad.stderr
