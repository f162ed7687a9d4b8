"""Benchmark: a campaign's wall time in one process, in two, and on a two-worker Dask cluster.

    python -m mavfleet.tools.bench.sweep [--scenario paper] [--seeds 1]
    python -m mavfleet.tools.bench.sweep --campaign --seeds 1-10      # the 160 runs, on every core

The paper's 16-point grid (h, rho, mu; `mavfleet sweep`'s default) for --seeds, flown (a) one run after
another (--jobs 1), (b) in two local processes (--jobs 2), (c) on a Dask LocalCluster of two worker
processes (Client.map, as `--scheduler` does). Prints each wall time and the ratios to (a), and checks
that (b) and (c) flew the same message streams as (a). Targets (the campaigns issue's): (b)/(a) <= 0.6,
(c)/(a) <= 0.7; exit 1 if missed. With --campaign: only the grid for --seeds on every core, its wall
time, and a check that every run finished (exit 1 if one failed).
"""

from __future__ import annotations

import argparse
import time

from mavfleet.tools.sweep import PAPER_GRID, default_jobs, parse_seeds, plan, run_campaign

TARGET_JOBS2, TARGET_DASK = 0.6, 0.7


def timed(specs, **how) -> tuple[float, dict]:
    t0 = time.perf_counter()
    rows = list(run_campaign(specs, **how))
    wall = time.perf_counter() - t0
    failed = [r for r in rows if r["status"] != "ok"]
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed, the first: {failed[0]['error']}")
    return wall, {(r["number"], r["seed"]): r["sha256"] for r in rows}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--campaign", action="store_true", help="only the grid on every core: its wall time")
    args = ap.parse_args(argv)
    specs = plan(args.scenario, [], PAPER_GRID, parse_seeds(args.seeds))
    if args.campaign:
        jobs = default_jobs()
        t0 = time.perf_counter()
        rows = list(run_campaign(specs, jobs=jobs))
        wall = time.perf_counter() - t0
        failed = sum(r["status"] != "ok" for r in rows)
        print(f"sweep benchmark: {len(specs)} runs of {args.scenario} (16 points x {len(specs) // 16} seeds) "
              f"on {jobs} processes: {wall:.0f} s wall ({wall / len(specs):.1f} s a run), {failed} failed")  # fmt: skip
        return 1 if failed else 0
    from distributed import LocalCluster

    a, streams = timed(specs, jobs=1)
    b, streams_b = timed(specs, jobs=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        c, streams_c = timed(specs, scheduler=cluster.scheduler_address)
    same = streams == streams_b == streams_c
    met = b / a <= TARGET_JOBS2 and c / a <= TARGET_DASK and same
    print(f"sweep benchmark: {len(specs)} runs of {args.scenario} (the paper's grid, seeds {args.seeds})")
    print(f"(a) --jobs 1                     : {a:6.1f} s wall")
    print(f"(b) --jobs 2                     : {b:6.1f} s wall, (b)/(a) = {b / a:.2f}, target <= {TARGET_JOBS2}")
    print(f"(c) Dask LocalCluster, 2 workers : {c:6.1f} s wall, (c)/(a) = {c / a:.2f}, target <= {TARGET_DASK}")
    print(f"the same message streams in (a), (b) and (c): {'yes' if same else 'NO'}")
    print(f"targets: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
