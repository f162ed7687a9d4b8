"""Benchmark: how fast a fleet runs on this machine, and how late its control loops are.

    python -m mavfleet.tools.bench.fleet [--sizes 1,4,16,32] [--seconds 12]
    python -m mavfleet.tools.bench.fleet --signing [--sizes 16] [--runs 3]

For each fleet size N, all default MAVLink streams on (nobody listening; the frames are
still built and sent): (a) paced at 1x real time, the 99th-percentile and worst lateness
of a control tick against its wall-clock schedule; (b) unpaced (asked for 100x), the speed
factor the fleet sustains, i.e. the highest it can be run at. Workers: one per core.

With --signing: the unpaced speed of the same fleet with MAVLink 2 signing on (every frame signed,
SHA-256) against off, alternating, median over --runs; the overhead target is <= 10 % (exit 1 if
missed).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
import statistics
import tempfile
import time

from mavfleet.sitl.fleet import FleetConfig, WorkerReport, run_worker

FIRST_INSTANCE = 100  # ports 14640.., clear of a fleet a developer may be running


SIGNING_OVERHEAD_TARGET = 0.10


def measure(n: int, speed: float, seconds: float, signing_key: bytes | None = None) -> list[WorkerReport]:
    """Run n vehicles at `speed` for `seconds` of wall time; the workers' last reports."""
    cfg = FleetConfig(count=n, speed=speed, first_instance=FIRST_INSTANCE, report_period_s=seconds / 2,
                      signing_key=signing_key, state_dir=tempfile.mkdtemp(prefix="mavfleet-bench-"))  # fmt: skip
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    reports: mp.Queue = ctx.Queue()
    workers = cfg.worker_count()
    instances = cfg.instances()
    start = time.monotonic() + 3.0 + 0.1 * n
    procs = [
        ctx.Process(target=run_worker, args=(w, cfg, instances[w::workers], start, stop, reports))
        for w in range(workers)
    ]
    for p in procs:
        p.start()
    last: dict[int, WorkerReport] = {}
    deadline = start + seconds
    while time.monotonic() < deadline + 1.0:
        try:
            r = reports.get(timeout=0.5)
        except queue.Empty:
            continue
        if r.error:
            raise RuntimeError(r.error)
        if r.ready or r.faults:
            continue
        last[r.worker] = r
    stop.set()
    for p in procs:
        p.join(timeout=20)
    if len(last) < workers:
        raise RuntimeError(f"only {len(last)} of {workers} workers reported")
    return list(last.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1,4,16,32")
    ap.add_argument("--seconds", type=float, default=12.0, help="wall seconds per measurement")
    ap.add_argument("--signing", action="store_true", help="signing on against off (default size 16)")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    if args.signing:
        return signing_overhead([int(x) for x in (args.sizes if args.sizes != "1,4,16,32" else "16").split(",")],
                                args.seconds, args.runs)  # fmt: skip
    print(f"fleet benchmark: {mp.cpu_count()} cores, default streams on two links per vehicle")
    print(
        f"{'N':>4} {'1x: achieved':>13} {'p99 late (ms)':>14} {'worst (ms)':>11} {'period (ms)':>12} {'max speed':>10}"
    )
    for n in (int(x) for x in args.sizes.split(",")):
        paced = measure(n, 1.0, args.seconds)
        achieved = min(r.speed for r in paced)
        p99 = max(r.p99_lateness_ms for r in paced)
        worst = max(r.worst_lateness_ms for r in paced)
        period = paced[0].control_period_ms
        unpaced = measure(n, 100.0, args.seconds)
        top = min(r.speed for r in unpaced)  # the slowest worker sets the fleet's pace
        print(f"{n:>4} {achieved:>12.2f}x {p99:>14.2f} {worst:>11.2f} {period:>12.2f} {top:>9.1f}x", flush=True)
    return 0


def signing_overhead(sizes: list[int], seconds: float, runs: int) -> int:
    key = bytes(range(32))
    ok = True
    for n in sizes:
        off, on = [], []
        for _ in range(runs):
            off.append(min(r.speed for r in measure(n, 100.0, seconds)))
            on.append(min(r.speed for r in measure(n, 100.0, seconds, key)))
        a, b = statistics.median(off), statistics.median(on)
        overhead = a / b - 1.0
        met = overhead <= SIGNING_OVERHEAD_TARGET
        ok &= met
        print(f"N={n}: unpaced speed signing off {a:.1f}x (runs {', '.join(f'{x:.1f}' for x in off)}), on {b:.1f}x "
              f"(runs {', '.join(f'{x:.1f}' for x in on)}); overhead {overhead:+.1%}, target <= "
              f"{SIGNING_OVERHEAD_TARGET:.0%}: {'met' if met else 'MISSED'}", flush=True)  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
