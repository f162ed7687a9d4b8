"""The paper's 180 s mission (section 5) in lockstep, closed loop on the vehicles' estimates, full physics,
default sensor noise, wind off, Table 3 #15 (rho = 3.8, mu = 0.1, h = 20).

Seed 1 must reach the paper's RMS (<= 0.03 m per axis). The paper's max |error| (<= 0.12 m) is one
flight's peak, which moves by a centimetre from seed to seed with the sensor noise at the moment the vehicles
lift off (PX4's smooth takeoff, control/takeoff.py): `python -m mavfleet.tools.bench.formation` checks it
as the 95th percentile over seeds 1-10, and here seed 1's peak must stay under MAX_M. Part of the
error comes from the two vehicles' position-estimate errors, which no controller acting on estimates
can remove (0.022-0.024 m RMS per axis over seeds 1-10, `python -m mavfleet.tools.bench.formation`),
so the test also bounds what the loop adds on top of that floor, and checks that V1, now an MPC
agent against V0, keeps to the reference.
"""

from __future__ import annotations

import math

from mavfleet.tools.formation_run import format_table

CONTROL_RMS_M = 0.025  # what the loop may add to the estimate floor (in quadrature), per axis
MAX_M = 0.16  # about five times the RMS: the corners of the rectangle and the take-off


def test_paper_mission_closes_the_loop_down_to_the_estimate_floor(paper_run) -> None:
    result = paper_run  # the shipped paper.toml, flown in lockstep (conftest)
    scenario = result.scenario
    v1, v2 = result.followers
    assert (v1.vehicle, v1.leader, v2.vehicle, v2.leader) == (1, 0, 2, 1)
    w = v2.whole  # Table 3 #15
    assert w.rms_x_m <= 0.03 and w.rms_y_m <= 0.03, format_table(result)
    for f in (v1, v2):
        w = f.whole
        floor_x, floor_y = result.estimate_floor(f)
        control_x = math.sqrt(max(0.0, w.rms_x_m**2 - floor_x**2))
        control_y = math.sqrt(max(0.0, w.rms_y_m**2 - floor_y**2))
        assert control_x <= CONTROL_RMS_M and control_y <= CONTROL_RMS_M, (floor_x, floor_y, format_table(result))
        assert w.max_x_m <= MAX_M and w.max_y_m <= MAX_M, format_table(result)
    for phase in v2.phases:
        airborne = scenario.formation.reference.sample(phase.start_s)[0][2] < -0.5
        if phase.name.split()[1] == "hold" and airborne:  # holds in the air must be near the floor
            assert phase.rms_x_m < 0.045 and phase.rms_y_m < 0.045, phase
    assert result.solver_failures == 0
    assert result.sim_s < 200  # landed and disarmed soon after the 180 s mission
