"""Benchmark: how fast a fleet runs on this machine, and how late its control loops are.

    python -m mavfleet.tools.bench.fleet [--sizes 64,96,128] [--seconds 8] [--target 128] [--physics-rate 1000]
    python -m mavfleet.tools.bench.fleet --signing [--sizes 16] [--runs 3]

For each fleet size N, every vehicle flying (armed, hovering at 5 m), all default MAVLink streams
on both links: (a) paced at 1x real time,
the 99th-percentile and worst lateness of a control tick against its wall-clock schedule;
(b) unpaced (asked for 100x), the speed factor the fleet sustains, i.e. the highest it can be
run at. Workers: one per core. The frames go to ports of the benchmark's own (API 14640+i, and
a GCS socket it binds on an ephemeral port), never into a ground station a user has open.

The target (the performance issue's): --target vehicles hold 1x real time with the p99 lateness
under one control period; exit 1 if missed. The same-run baseline: bare JSBSim stepping our model on
constant commands (tools.bench.bare, medians of 5, before the fleets and after), as the number of
vehicles of bare physics the cores could step at 1x: one model stepped alone, from the CPU's caches, and
a worker's share of the target's models (64 on 2 cores) stepped in turn, a control period each, as a
worker steps its vehicles; the second is the bare limit of a fleet. On a shared host their speed moves by
10 % and more within an hour, and the fleet's figures with it.

With --physics-rate: the vehicles and the bare baseline step JSBSim that often instead of 1000 times a second
(`mavfleet sitl --physics-rate`); the figures are printed, but the target is for the default 1 kHz and is
checked only there.

With --signing: the unpaced speed of the same fleet with MAVLink 2 signing on (every frame signed,
SHA-256) against off, alternating, median over --runs; the overhead target is <= 10 % (exit 1 if
missed).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
import socket
import statistics
import tempfile
import time
from dataclasses import dataclass

from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_recorder import run_recorder
from mavfleet.sitl.fleet_reports import WorkerFailed, WorkerProgress
from mavfleet.sitl.fleet_worker import FleetSchedule, run_worker
from mavfleet.tools.bench.bare import PHYSICS_RATE_HZ, bare_jsbsim, bare_jsbsim_in_turn

FIRST_INSTANCE = 100  # ports 14640.., clear of a fleet a developer may be running
LAST_INSTANCE = 254  # a fleet of more than 154 starts lower, so that its sysids fit 1..255 (FleetConfig)


SIGNING_OVERHEAD_TARGET = 0.10
TARGET_VEHICLES = 128
TAKEOFF_M = 5.0
WARM_UP_S = 18.0  # wall seconds for the estimators to converge (about 11 s simulated) and the climb to 5 m


def gcs_sink() -> socket.socket:
    """A UDP socket of the benchmark's own for the vehicles' GCS link: a listener, as a ground station is."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


def measure(
    n: int,
    speed: float,
    seconds: float,
    signing_key: bytes | None = None,
    record: str | None = None,
    physics_rate_hz: int | None = None,
) -> list[WorkerProgress]:
    """Fly n vehicles (armed, hovering at 5 m) at `speed` for `seconds` of wall time after their takeoff;
    the workers' last reports. record: an MCAP path to record to, as `mavfleet sitl --record` does;
    physics_rate_hz: as --physics-rate (None: the default)."""
    sink = gcs_sink()
    try:
        return _measure(n, speed, seconds, signing_key, sink.getsockname()[1], record, physics_rate_hz)
    finally:
        sink.close()


def _measure(n, speed, seconds, signing_key, gcs_port, record, physics_rate_hz) -> list[WorkerProgress]:
    first = min(FIRST_INSTANCE, LAST_INSTANCE - n)
    cfg = FleetConfig(count=n, speed=speed, first_instance=first, report_period_s=seconds / 2,
                      signing_key=signing_key, state_dir=tempfile.mkdtemp(prefix="mavfleet-bench-"),
                      gcs_remote_port=gcs_port, takeoff_m=TAKEOFF_M, record=record,
                      physics_rate_hz=physics_rate_hz)  # fmt: skip
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    reports: mp.Queue = ctx.Queue()
    workers = cfg.worker_count()
    instances = cfg.instances()
    start_s = time.monotonic() + 3.0 + 0.1 * n
    start = FleetSchedule(ctx)
    start.set(start_s)  # a fixed instant, so that the measurement's end is known
    records = [ctx.Queue() for _ in range(workers)] if record else None  # one a worker, as sitl.fleet's
    procs = [
        ctx.Process(
            target=run_worker,
            args=(w, cfg, instances[w::workers], start, stop, reports, None, records[w] if records else None),
        )  # fmt: skip
        for w in range(workers)
    ]
    if record:
        gone = ctx.Array("b", workers, lock=False)  # none dies here
        procs.append(ctx.Process(target=run_recorder, args=(record, records, gone, {}, cfg.home)))
    for p in procs:
        p.start()
    last: dict[int, WorkerProgress] = {}
    deadline = start_s + WARM_UP_S + seconds  # booted, converged, armed and climbed: then measured
    while time.monotonic() < deadline + 1.0:
        try:
            r = reports.get(timeout=0.5)
        except queue.Empty:
            continue
        if isinstance(r, WorkerFailed):
            raise RuntimeError(r.error)
        if isinstance(r, WorkerProgress):
            last[r.worker] = r
    stop.set()
    for p in procs:
        p.join(timeout=20)
    if len(last) < workers:
        raise RuntimeError(f"only {len(last)} of {workers} workers reported")
    return list(last.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="64,96,128")
    ap.add_argument("--target", type=int, default=TARGET_VEHICLES, help="vehicles that must hold 1x (0: no check)")
    ap.add_argument("--seconds", type=float, default=8.0, help="wall seconds per measurement")
    ap.add_argument("--signing", action="store_true", help="signing on against off (default size 16)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--physics-rate", type=int, default=PHYSICS_RATE_HZ, metavar="HZ",
                    help="JSBSim steps per second (the target is checked at the default only)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.signing:
        return signing_overhead([int(x) for x in (args.sizes if args.sizes != "64,96,128" else "16").split(",")],
                                args.seconds, args.runs)  # fmt: skip
    cores = mp.cpu_count()
    rate = args.physics_rate
    print(f"fleet benchmark: {cores} cores, default streams on two links per vehicle, physics at {rate} Hz")
    per_worker = max(1, (args.target or TARGET_VEHICLES) // cores)
    before = bare_capacity(cores, per_worker, rate)
    print(f"same-run baseline, {before.line(cores, per_worker)}", flush=True)
    print(
        f"{'N':>4} {'flying':>7} {'1x: achieved':>13} {'p99 late (ms)':>14} {'worst (ms)':>11} {'period (ms)':>12} "
        f"{'max speed':>10}"
    )
    sizes = [int(x) for x in args.sizes.split(",")]
    if args.target and args.target not in sizes:
        sizes.append(args.target)
    held: dict[int, bool] = {}
    for n in sizes:
        paced = measure(n, 1.0, args.seconds, physics_rate_hz=rate)
        achieved = min(r.speed for r in paced)
        p99 = max(r.p99_lateness_ms for r in paced)
        worst = max(r.worst_lateness_ms for r in paced)
        period = paced[0].control_period_ms
        unpaced = measure(n, 100.0, args.seconds, physics_rate_hz=rate)
        top = min(r.speed for r in unpaced)  # the slowest worker sets the fleet's pace
        flying = min(sum(r.flying for r in paced), sum(r.flying for r in unpaced))
        held[n] = achieved >= 0.99 and p99 < period and flying == n
        print(f"{n:>4} {flying:>7} {achieved:>12.2f}x {p99:>14.2f} {worst:>11.2f} {period:>12.2f} {top:>9.1f}x",
              flush=True)  # fmt: skip
    after = bare_capacity(cores, per_worker, rate)
    print(f"after the fleets, {after.line(cores, per_worker)}")
    largest = max((n for n in held if held[n]), default=0)
    of_bare = largest / statistics.median([before.in_turn, after.in_turn])
    if not args.target or rate != PHYSICS_RATE_HZ:
        print(f"largest size that held 1x: {largest} ({of_bare:.2f} of bare JSBSim's in turn at {rate} Hz)"
              + ("; the target is for 1000 Hz physics: not checked" if args.target else ""))  # fmt: skip
        return 0
    met = held[args.target]
    print(f"target: {args.target} vehicles at 1x with p99 lateness under one control period: "
          f"{'met' if met else 'MISSED'} (largest size that held: {largest}, "
          f"{of_bare:.2f} of bare JSBSim's in turn)")  # fmt: skip
    return 0 if met else 1


@dataclass(frozen=True)
class BareCapacity:
    """How many vehicles' bare JSBSim models the cores could step at 1x real time."""

    alone: float  # each as fast as one model stepped alone (from the CPU's caches)
    in_turn: float  # stepped as a worker steps its vehicles: per_worker models in turn on each core

    def line(self, cores: int, per_worker: int) -> str:
        return (f"bare JSBSim: one model alone at {self.alone / cores:.0f}x real time ({self.alone:.0f} vehicles of "
                f"bare physics on {cores} cores at 1x); {per_worker} models stepped in turn, as a worker steps its "
                f"vehicles: {self.in_turn:.0f} vehicles at 1x")  # fmt: skip


def bare_capacity(cores: int, per_worker: int, physics_rate_hz: int = PHYSICS_RATE_HZ, runs: int = 5) -> BareCapacity:
    """The median speed of one model alone (tools.bench.bare.bare_jsbsim, 30 simulated seconds a run) and of each of
    per_worker models stepped in turn (bare_jsbsim_in_turn, 2 simulated seconds a run), as vehicles on `cores`."""
    airframe = FleetConfig().airframe
    alone = statistics.median(bare_jsbsim(airframe, 30.0, physics_rate_hz) for _ in range(runs))
    each = bare_jsbsim_in_turn(airframe, per_worker, 2.0, runs, physics_rate_hz)
    return BareCapacity(cores * alone, cores * per_worker * each)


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
