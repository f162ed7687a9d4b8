"""Benchmark: one vehicle flying the square in lockstep, against bare JSBSim stepping.

    python -m mavfleet.tools.bench.vehicle [--repeats 5] [--airframe quad_x]

(a) bare JSBSim: the same airframe at the same physics rate, constant rotor commands,
    stepped in a Python loop with nothing else;
(b) the full vehicle: physics, sensors, estimator, autopilot, flying takeoff, the 10 m
    square and landing (tools.demo.fly_square).
Prints simulated seconds per wall second for each (median of the repeats) and (b)/(a).
"""

from __future__ import annotations

import argparse
import statistics
import time

import jsbsim

from mavfleet.sitl import load_airframe
from mavfleet.sitl.quadrotor import _silence_jsbsim
from mavfleet.tools.demo import fly_square

PHYSICS_RATE_HZ = 1000


def bare_jsbsim(airframe: str, sim_seconds: float) -> float:
    """Simulated seconds per wall second of JSBSim alone, hovering on constant commands."""
    af = load_airframe(airframe)
    _silence_jsbsim()
    folder = af.folder
    fdm = jsbsim.FGFDMExec(str(folder.parent))
    fdm.set_debug_level(0)
    fdm.set_dt(1.0 / PHYSICS_RATE_HZ)
    fdm.load_model_with_paths(folder.name, str(folder.parent), str(folder.parent), str(folder))
    fdm["ic/h-agl-ft"] = 10.0
    fdm.run_ic()
    for i in range(len(af.rotors)):
        fdm[f"rotors/rotor-{i + 1}/cmd-norm"] = af.hover_command
    steps = round(sim_seconds * PHYSICS_RATE_HZ)
    run = fdm.run
    t0 = time.perf_counter()
    for _ in range(steps):
        run()
    return sim_seconds / (time.perf_counter() - t0)


def full_vehicle(airframe: str) -> tuple[float, float]:
    """(simulated s per wall s, simulated s) of the whole square flight."""
    result = fly_square(airframe)
    return result.flight_s / result.wall_s, result.flight_s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--airframe", default="quad_x")
    args = ap.parse_args(argv)
    bare, full = [], []
    flight_s = 0.0
    for _ in range(args.repeats):
        bare.append(bare_jsbsim(args.airframe, 40.0))
        speed, flight_s = full_vehicle(args.airframe)
        full.append(speed)
    b, f = statistics.median(bare), statistics.median(full)
    print(f"vehicle benchmark: {args.airframe}, physics {PHYSICS_RATE_HZ} Hz, median of {args.repeats}")
    runs_a = ", ".join(f"{x:.0f}" for x in bare)
    runs_b = ", ".join(f"{x:.0f}" for x in full)
    print(f"(a) bare JSBSim, constant rotor commands  : {b:7.1f} x real time  (runs: {runs_a})")
    print(f"(b) full vehicle flying the square ({flight_s:.0f} s): {f:7.1f} x real time  (runs: {runs_b})")
    print(f"(b)/(a) = {f / b:.2f}   targets: (b) >= 50x, (b)/(a) >= 0.40")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
