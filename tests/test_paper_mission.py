"""The paper's 180 s mission (section 5) in lockstep, full physics and default sensor noise, wind off:
Table 3 #15 (rho = 3.8, mu = 0.1, h = 20) must reach max |error| <= 0.12 m and RMS <= 0.03 m on both axes."""

from __future__ import annotations

from mavfleet.formation.scenario import bundled_scenarios, load_scenario
from mavfleet.tools.formation_run import format_table, run_lockstep

PAPER = bundled_scenarios()["paper"]  # the installed, shipped file


def test_paper_mission_reaches_the_papers_best() -> None:
    scenario = load_scenario(PAPER)
    result = run_lockstep(scenario)
    v2 = result.followers[1]
    assert (v2.vehicle, v2.leader) == (2, 1)
    w = v2.whole
    assert w.max_x_m <= 0.12 and w.max_y_m <= 0.12, format_table(result)
    assert w.rms_x_m <= 0.03 and w.rms_y_m <= 0.03, format_table(result)
    for phase in v2.phases:
        airborne = scenario.reference.sample(phase.start_s)[0][2] < -0.5
        if phase.name.split()[1] == "hold" and airborne:  # holds in the air must be near zero
            assert phase.rms_x_m < 0.04 and phase.rms_y_m < 0.04, phase
    assert result.solver_failures == 0
    assert result.sim_s < 200  # landed and disarmed soon after the 180 s mission
