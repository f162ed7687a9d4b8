"""The paper's grid (Tables 2-3) in lockstep: its trends must hold. Slow: 16 runs of the 180 s mission."""

from __future__ import annotations

import os
from itertools import pairwise

import pytest

from mavfleet.formation.scenario import bundled_scenarios, load_scenario
from mavfleet.tools.sweep import run_grid

PAPER = bundled_scenarios()["paper"]  # the installed, shipped file
FLOOR_M = 0.002  # below this, RMS differences are sensor noise, not the controller


@pytest.mark.slow
def test_paper_grid_trends() -> None:
    rms = {}
    for _, m, rows in run_grid(load_scenario(PAPER), [0.5, 1.5, 3.5, 3.8], [0.1, 0.5], [10, 20], os.cpu_count() or 1):
        w = rows[0].whole
        rms[(m.rho_x, m.mu, m.horizon)] = max(w.rms_x_m, w.rms_y_m)
    for mu in (0.1, 0.5):
        for h in (10, 20):
            series = [rms[(rho, mu, h)] for rho in (0.5, 1.5, 3.5, 3.8)]
            assert all(b <= a + FLOOR_M for a, b in pairwise(series)), (mu, h, series)  # falls with rho
            assert series[0] > series[-1] + 0.01
    for rho in (0.5, 1.5, 3.5, 3.8):
        for h in (10, 20):
            assert rms[(rho, 0.5, h)] >= rms[(rho, 0.1, h)] - FLOOR_M  # rises with mu
        for mu in (0.1, 0.5):
            assert rms[(rho, mu, 20)] <= rms[(rho, mu, 10)] + FLOOR_M  # falls from h = 10 to 20
    assert rms[(0.5, 0.5, 20)] < rms[(0.5, 0.5, 10)] - 0.05
