"""Closed-loop formation figures over seeds: the paper mission (Table 3 #15) as shipped, in lockstep.

    python -m mavfleet.tools.bench.formation [--seeds 1-10] [--jobs 2] [--scenario paper] [--set KEY=VALUE ...]

For every seed it flies the scenario and prints each vehicle's Table 2 figures (ground truth,
eq. 24) beside its estimate floor: the RMS of the difference between the two vehicles'
position-estimate errors (V1's own against V0), the part of the error that no controller acting
on the vehicles' estimates can remove. Then the median and 95th percentile over the seeds,
against the targets (95th percentile of V2's max <= 0.12 m and RMS <= 0.03 m per axis). Exits 1
when a target is missed.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys

import numpy as np

from mavfleet.formation.scenario import load_scenario
from mavfleet.tools.formation_run import run_lockstep

TARGET_MAX_M = 0.12
TARGET_RMS_M = 0.03
FIGURES = ("max_x", "max_y", "rms_x", "rms_y", "floor_x", "floor_y")


def seed_range(text: str) -> list[int]:
    """'1-10' or '1,3,5' -> seeds."""
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return out


def fly(job: tuple[str, list[str], int]) -> tuple[int, dict[int, dict[str, float]]]:
    scenario_name, overrides, seed = job
    scenario = load_scenario(scenario_name, [*overrides, f"sim.seed={seed}"])
    result = run_lockstep(scenario)
    rows = {}
    for f in result.followers:
        fx, fy = result.estimate_floor(f)
        w = f.whole
        rows[f.vehicle] = dict(zip(FIGURES, (w.max_x_m, w.max_y_m, w.rms_x_m, w.rms_y_m, fx, fy), strict=True))
    return seed, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mavfleet.tools.bench.formation", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=seed_range, default=seed_range("1-10"))
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    jobs = [(args.scenario, args.set, s) for s in args.seeds]
    results: dict[int, dict[int, dict[str, float]]] = {}
    head = "  ".join(f"{f:>7}" for f in FIGURES)
    print(f"{args.scenario} {' '.join(args.set)}: {len(jobs)} seeds, errors in m (ground truth, eq. 24)")
    print(f"{'seed':>4} {'veh':>4}  {head}", flush=True)
    with mp.get_context("spawn").Pool(max(1, min(args.jobs, len(jobs)))) as pool:
        for seed, rows in pool.imap(fly, jobs):
            results[seed] = rows
            for vid, r in rows.items():
                print(f"{seed:>4} {'V' + str(vid):>4}  " + "  ".join(f"{r[f]:7.3f}" for f in FIGURES), flush=True)
    ok = True
    for vid in sorted(next(iter(results.values()))):
        table = np.asarray([[results[s][vid][f] for f in FIGURES] for s in sorted(results)])
        median, p95 = np.median(table, axis=0), np.percentile(table, 95, axis=0)
        print(f"{'med':>4} {'V' + str(vid):>4}  " + "  ".join(f"{x:7.3f}" for x in median))
        print(f"{'p95':>4} {'V' + str(vid):>4}  " + "  ".join(f"{x:7.3f}" for x in p95))
        if vid == 2:
            checks = [
                ("p95 max x", p95[0], TARGET_MAX_M),
                ("p95 max y", p95[1], TARGET_MAX_M),
                ("p95 RMS x", p95[2], TARGET_RMS_M),
                ("p95 RMS y", p95[3], TARGET_RMS_M),
            ]
            for name, value, target in checks:
                met = value <= target
                ok &= met
                print(f"V2 {name}: {value:.3f} m, target <= {target:.2f} m: {'met' if met else 'MISSED'}")
            print(f"V2 estimate floor (p95): x {p95[4]:.3f} y {p95[5]:.3f} m")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
