"""Benchmark: the paper run (`mavfleet run paper`) against bare JSBSim stepping its two vehicles.

    python -m mavfleet.tools.bench.paper [--repeats 3]

(a) bare JSBSim: both vehicles' airframes at the physics rate, constant rotor commands, for the
    run's simulated time, in a Python loop with nothing else;
(b) the paper run in lockstep: the two vehicles, their MAVLink endpoints, the formation daemon
    and its MPC solves.
Prints both wall times (median of the repeats), the ratio, Table 2's message-stream SHA-256, and
the compile time the jitted control loops cost on a cold cache (a first run's wall time less a
warm one's, median of three). Targets (the performance issue's): (b)/(a) <= 2.5; cold-cache compile <= 2 s;
exit 1 if missed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from mavfleet.tools.bench.bare import bare_jsbsim
from mavfleet.tools.formation_run import run_lockstep
from mavfleet.tools.scenario import bundled_scenarios, load_scenario

TARGET_RATIO = 2.5
TARGET_COLD_COMPILE_S = 2.0


def paper_run() -> tuple[float, float, str]:
    """(wall s, simulated s, message-stream SHA-256) of the paper run."""
    scenario = load_scenario(bundled_scenarios()["paper"])
    t0 = time.perf_counter()
    result = run_lockstep(scenario)
    return time.perf_counter() - t0, result.sim_s, result.stream_sha256


def cold_compile_s(pairs: int = 3) -> float:
    """Wall time of `mavfleet run paper` on an empty JIT cache less that of a warm one (fresh processes),
    median of `pairs`."""
    costs = []
    for _ in range(pairs):
        walls = []
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "MAVFLEET_NUMBA_CACHE": cache, "NUMBA_CACHE_DIR": cache}
            for _ in range(2):
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "run", "paper"], env=env, check=True,
                               stdout=subprocess.DEVNULL)  # fmt: skip
                walls.append(time.perf_counter() - t0)
        costs.append(walls[0] - walls[1])
    return statistics.median(costs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    runs, bares = [], []
    sim_s, sha = 0.0, ""
    for _ in range(args.repeats):
        wall, sim_s, sha = paper_run()
        runs.append(wall)
        vehicles = load_scenario(bundled_scenarios()["paper"]).simulation.vehicles
        bares.append(sum(sim_s / bare_jsbsim(v.airframe, 20.0) for v in vehicles))  # one after the other, one core
    a, b = statistics.median(bares), statistics.median(runs)
    cold = cold_compile_s()
    ratio_met, cold_met = b / a <= TARGET_RATIO, cold <= TARGET_COLD_COMPILE_S
    print(f"paper benchmark: {sim_s:.0f} s simulated, median of {args.repeats}")
    print(f"(a) bare JSBSim, two vehicles : {a:6.2f} s wall  (runs: {', '.join(f'{x:.2f}' for x in bares)})")
    print(f"(b) mavfleet run paper        : {b:6.2f} s wall  (runs: {', '.join(f'{x:.2f}' for x in runs)})")
    print(f"message stream sha256 {sha[:16]}")
    print(f"(b)/(a) = {b / a:.2f}, target <= {TARGET_RATIO}: {'met' if ratio_met else 'MISSED'}")
    print(f"JIT compile on a cold cache: {cold:.2f} s, target <= {TARGET_COLD_COMPILE_S:.0f} s: "
          f"{'met' if cold_met else 'MISSED'}")  # fmt: skip
    return 0 if ratio_met and cold_met else 1


if __name__ == "__main__":
    raise SystemExit(main())
