"""Benchmark: where one fleet vehicle's control tick goes, in a worker of many flying vehicles.

    python -m mavfleet.tools.bench.tick [--vehicles 32] [--seconds 4] [--bytecodes] [--instructions] [--cache-misses]

Builds --vehicles vehicles as a fleet worker does (MAVLink endpoints on UDP, to sockets of the
benchmark's own, watched by one epoll), flies them to a 5 m hover, then steps them all for --seconds of
simulated time in one process, unpaced, as the worker does (one poll, then each part of the tick for all
the vehicles in turn, sitl.mavlink_vehicle.tick_all): the microseconds per vehicle-tick in all (the
median of five blocks), then in each part (the JSBSim steps, sensors, estimator, the rest of the
autopilot and its 50 Hz loop, the MAVLink endpoint), beside bare JSBSim stepping the same vehicles'
models in the same run (also the median of five blocks). The parts are timed by wrapping them, which
adds a little. With --bytecodes, also the Python bytecodes and calls per vehicle-tick and the files they
run in (counted with sys.settrace over 0.2 s simulated): on a noisy machine a figure that does not move
from run to run. The tick less bare JSBSim comes to about 17 ns a bytecode in a worker, an average only:
a keyword call or zip(strict=True) costs far more than its bytecodes say, so time a change itself. With
--instructions, also the machine instructions of a vehicle-tick and of its JSBSim steps, counted by valgrind's
callgrind in a child process (tools.bench.instructions, about 2 minutes): the same count run after run.
With --cache-misses, also the last-level cache misses of a vehicle-tick with 64 vehicles in the worker, from
callgrind's simulation of this host's caches (tools.bench.cache_misses, about 5 minutes): what the instruction
count does not see, the memory traffic of a worker's vehicles.
Target (the performance issue's, 128 vehicles on 2 cores with a p99 margin): <= 50 us per
vehicle-tick; exit 1 if missed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict

from mavfleet.autopilot.mavlink.links import ReadinessPoller
from mavfleet.tools.bench.bare import step_in_turn
from mavfleet.tools.bench.cache_misses import count_cache_misses
from mavfleet.tools.bench.hover import hovering_fleet, run
from mavfleet.tools.bench.instructions import count_instructions

TARGET_US = 50.0
BLOCKS = 5
FIRST_INSTANCE = 120


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=4.0, help="simulated seconds measured")
    ap.add_argument("--bytecodes", action="store_true", help="count the Python bytecodes of a vehicle-tick too")
    ap.add_argument("--instructions", action="store_true", help="count its machine instructions too, under valgrind")
    ap.add_argument("--cache-misses", action="store_true", help="and its last-level cache misses with 64 vehicles")
    args = ap.parse_args(argv)
    fleet, poller, close = hovering_fleet(args.vehicles, FIRST_INSTANCE)
    try:
        flying = sum(v.flying for v in fleet)
        block = args.seconds / BLOCKS  # medians of blocks: a burst of the host's other load moves one block only
        plain = statistics.median(run(fleet, poller, block) for _ in range(BLOCKS))
        counted = count_bytecodes(fleet, poller, 0.2) if args.bytecodes else None  # before the timers go in
        parts = timed_parts(fleet, poller, args.seconds)
        bare = statistics.median(bare_jsbsim(fleet, block) for _ in range(BLOCKS))
    finally:
        close()
    n = len(fleet)
    print(f"tick benchmark: {n} vehicles ({flying} flying), {args.seconds:g} s simulated, one process")
    print(f"  per vehicle-tick: {plain:6.1f} us   (bare JSBSim, the same models: {bare:5.1f} us), "
          f"medians of {BLOCKS} blocks")  # fmt: skip
    for name, us in parts.items():  # in the order of the tick
        print(f"    {name:24s} {us:6.1f} us")
    if counted is not None:
        ops, calls, by_module = counted
        print(f"  Python per vehicle-tick: {ops:.0f} bytecodes in {calls:.0f} calls; by module:")
        for name, n in by_module[:10]:
            print(f"    {n:6.0f}  {name}")
    if args.instructions:
        print_instructions()
    if args.cache_misses:
        print_cache_misses()
    met = plain <= TARGET_US
    print(f"target <= {TARGET_US:g} us per vehicle-tick: {'met' if met else 'MISSED'}")
    return 0 if met else 1


def print_instructions() -> None:
    counted = count_instructions()
    if counted is None:
        print("  machine instructions: valgrind is not installed")
        return
    all_k, jsbsim_k = counted.per_vehicle_tick / 1e3, counted.jsbsim_per_vehicle_tick / 1e3
    print(f"  machine instructions per vehicle-tick (callgrind, {counted.vehicle_ticks} vehicle-ticks): {all_k:.1f}k,"
          f" of which JSBSim's steps {jsbsim_k:.1f}k; {counted.over_jsbsim:.2f}x JSBSim's own")  # fmt: skip


def print_cache_misses() -> None:
    counted = count_cache_misses()
    if counted is None:
        print("  cache misses: valgrind is not installed")
        return
    print(f"  last-level cache misses per vehicle-tick with {counted.vehicles} vehicles (callgrind's simulation of "
          f"this host's caches, {counted.vehicle_ticks} vehicle-ticks): {counted.reads:.0f} reads and "
          f"{counted.writes:.0f} writes, of which JSBSim's steps {counted.jsbsim_reads:.0f} and "
          f"{counted.jsbsim_writes:.0f} ({counted.jsbsim_share:.0%})")  # fmt: skip


def timed_parts(fleet, poller: ReadinessPoller, seconds: float) -> dict[str, float]:
    """The same run with the parts wrapped in timers; microseconds per vehicle-tick each, in the order wrapped."""
    spent: dict[str, int] = {}
    clock = time.perf_counter_ns

    def wrap(obj, attr: str, label: str) -> None:
        inner = getattr(obj, attr)
        spent.setdefault(label, 0)

        def timed(*a, **k):
            t0 = clock()
            try:
                return inner(*a, **k)
            finally:
                spent[label] += clock() - t0

        setattr(obj, attr, timed)

    for v in fleet:  # in the order of the tick
        sv = v.vehicle
        wrap(sv.sim, "sensors", "sensors")
        wrap(sv.autopilot.estimator, "update", "estimator")
        wrap(sv.autopilot, "update", "autopilot after it")
        wrap(sv.autopilot, "_outer_loop", "  of which the 50 Hz loop")
        wrap(sv.sim, "advance", "JSBSim steps")  # the truth: where it is read (sensors, the endpoint)
        wrap(v.endpoint, "update", "MAVLink endpoint")
    ticks = round(seconds * fleet[0].control_rate_hz)
    run(fleet, poller, seconds)
    return {k: x / ticks / len(fleet) / 1000 for k, x in spent.items()}


def count_bytecodes(fleet, poller: ReadinessPoller, seconds: float) -> tuple[float, float, list[tuple[str, float]]]:
    """Bytecodes and Python calls per vehicle-tick over `seconds` of simulated time, and the bytecodes per
    vehicle-tick of each module they ran in, most first (sys.settrace opcode events)."""
    ops: dict[str, int] = defaultdict(int)
    calls = 0

    def trace(frame, event, arg):
        nonlocal calls
        if event == "call":
            frame.f_trace_opcodes = True
            calls += 1
        elif event == "opcode":
            ops[frame.f_globals.get("__name__", "?")] += 1
        return trace

    ticks = round(seconds * fleet[0].control_rate_hz)
    sys.settrace(trace)
    try:
        run(fleet, poller, seconds)
    finally:
        sys.settrace(None)
    per = ticks * len(fleet)
    by_module = sorted(((name, n / per) for name, n in ops.items()), key=lambda kv: -kv[1])
    return sum(ops.values()) / per, calls / per, by_module


def bare_jsbsim(fleet, seconds: float) -> float:
    """Microseconds per vehicle-tick of the same JSBSim models stepped alone (4 physics steps a tick)."""
    steps = fleet[0].physics.physics_rate_hz // fleet[0].control_rate_hz
    ticks = round(seconds * fleet[0].control_rate_hz)
    return step_in_turn([v.physics.fdm for v in fleet], ticks, steps) * 1e6 / ticks / len(fleet)


if __name__ == "__main__":
    raise SystemExit(main())
