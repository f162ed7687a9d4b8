"""MPC solve times per tick (both models, p = 10 and 20) and the lockstep paper run's wall time.

    python -m mavfleet.tools.bench.mpc [--runs 3]

Per law and horizon, over warm solves closing a formation error behind a moving leader: the median
and p99 of the law's solver call (packing, the CasADi Function, the bounds check and warm start:
what the targets are for), of the bare CasADi Function call on the same packed input, and of the
law's whole tick (FormationLaw.step: the solve, the velocity bias, the predicted moves). Then the paper
mission in lockstep (vehicles + MAVLink + daemon) against the same two vehicles flown by
SimVehicle alone for as long (no MAVLink, no daemon): wall time, speed, and the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from mavfleet.formation.law import Agent, MeasuredState
from mavfleet.formation.laws import law_choice
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.tools.formation_run import run_lockstep
from mavfleet.tools.scenario import load_scenario


def solve_times(model: str, horizon: int, n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the solver call ms, the bare CasADi Function call on the same packed input ms, the law's tick ms) per tick."""
    law = law_choice(model, {"horizon": horizon}).build(Agent(2, 1, (2.0, 2.0), (-2.0, -2.0)))
    ours, bare, ticks = [], [], []
    solve = law.solver.solve

    def timed_solve(*args):
        t0 = time.perf_counter()
        out = solve(*args)
        ours.append(time.perf_counter() - t0)
        return out

    law.solver.solve = timed_solve  # the law calls its solver as it always does, timed
    own, lead = (0.0, 0.0, 0.0), (4.0, 1.0, 0.0)
    velocity = (0.0, 0.0)
    plan = np.tile([0.1, 0.0], (horizon, 1))
    for _ in range(n):
        t0 = time.perf_counter()
        move = law.track(MeasuredState(*own, *velocity), lead, plan)
        t1 = time.perf_counter()
        law.solver.function(law.solver.packed)
        bare.append(time.perf_counter() - t1)
        ticks.append(t1 - t0)
        own = law.advance(own, move.plan[0])
        velocity = move.velocity_ne_m_s
        lead = (lead[0] + 0.1, lead[1], lead[2])
    return tuple(np.asarray(x[20:]) * 1e3 for x in (ours, bare, ticks))  # type: ignore[return-value]


def bare_vehicles(scenario, sim_s: float) -> float:
    """Wall seconds for the scenario's vehicles, flown by SimVehicle alone, to hover for sim_s."""
    sim = scenario.simulation
    vehicles = [SimVehicle(v.airframe, seed=sim.seed(v.id), trace=False) for v in sim.vehicles]
    for v in vehicles:
        v.wait_ready()
        v.set_position_ned(0.0, 0.0, -5.0)
        v.start_offboard()
        v.arm()
    ticks = round(sim_s * 250)
    t0 = time.perf_counter()
    for k in range(ticks):
        for v in vehicles:
            if k % 25 == 0:
                v.set_position_ned(0.0, 0.0, -5.0)
            v.tick()
    return time.perf_counter() - t0


# median solve per tick at p = 20, by law (separation: its keep-out rows for four neighbours, none near)
TARGET_MS = {"holonomic": 0.3, "unicycle": 1.0, "separation": 1.0}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3, help="lockstep paper runs (medians)")
    args = ap.parse_args()
    ok = True
    for model in TARGET_MS:
        for h in (10, 20):
            ours, bare, ticks = solve_times(model, h)
            verdict = ""
            if h == 20:
                met = np.median(ours) <= TARGET_MS[model]
                ok &= met
                verdict = f"  | target <= {TARGET_MS[model]} ms: {'met' if met else 'MISSED'}"
            print(
                f"{model:9s} p={h:2d}: solve median {np.median(ours):.3f} ms  p99 {np.percentile(ours, 99):.3f} ms"
                f"  | bare CasADi call median {np.median(bare):.3f} ms  | ratio {np.median(ours) / np.median(bare):.2f}"
                f"  | law tick median {np.median(ticks):.3f} ms" + verdict
            )
    scenario = load_scenario("paper")
    walls, bares, sim_s = [], [], 0.0
    for _ in range(args.runs):
        r = run_lockstep(scenario)
        walls.append(r.wall_s)
        sim_s = r.sim_s
        bares.append(bare_vehicles(scenario, sim_s))
    w, b = statistics.median(walls), statistics.median(bares)
    print(f"paper run ({sim_s:.0f} s simulated, 2 vehicles): {w:.1f} s wall, {sim_s / w:.1f}x real time "
          f"(target <= 15 s)")  # fmt: skip
    print(
        f"the same vehicles alone (SimVehicle, no MAVLink, no daemon): {b:.1f} s wall; lockstep / alone = {w / b:.2f}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
