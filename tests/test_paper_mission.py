"""The paper's 180 s mission (section 5) in lockstep, full physics: a golden closed-loop regression.

The issue's target (Table 3 #15: max |error| <= 0.12 m, RMS <= 0.03 m on both axes) holds with
perfect sensors; with the default sensor noise the figures of this build are pinned instead
(max 0.17 / 0.11 m, RMS 0.033 / 0.030 m, see the issue note), so a regression shows.
"""

from __future__ import annotations

from pathlib import Path

from formation.scenario import load_scenario
from tools.lockstep import format_table, run_lockstep

PAPER = Path(__file__).parents[1] / "formation" / "scenarios" / "paper.toml"


def test_paper_mission_with_perfect_sensors_reaches_the_papers_best() -> None:
    result = run_lockstep(load_scenario(PAPER, ['sim.noise="none"']))
    w = result.followers[1].whole
    assert w.max_x_m <= 0.12 and w.max_y_m <= 0.12, format_table(result)
    assert w.rms_x_m <= 0.03 and w.rms_y_m <= 0.03, format_table(result)


def test_paper_mission_with_sensor_noise() -> None:
    result = run_lockstep(load_scenario(PAPER))
    v2 = result.followers[1]
    assert v2.whole.rms_x_m <= 0.036 and v2.whole.rms_y_m <= 0.033, format_table(result)
    assert v2.whole.max_x_m <= 0.19 and v2.whole.max_y_m <= 0.13, format_table(result)
    for phase in v2.phases:
        if phase.name.split()[1] == "hold":
            assert phase.rms_x_m < 0.06 and phase.rms_y_m < 0.06, phase
    assert result.solver_failures == 0
    assert result.sim_s < 200  # landed and disarmed soon after the 180 s mission
