"""Benchmark: one vehicle in lockstep, against bare JSBSim stepping the same airframe.

    python -m mavfleet.tools.bench.vehicle [--repeats 5] [--airframe quad_x]

(a) bare JSBSim: the same airframe at the same physics rate, constant rotor commands,
    stepped in a Python loop with nothing else;
(b) the vehicle: physics, sensors, estimator, autopilot, flying takeoff, the 10 m square and
    landing (tools.demo.fly_square);
(c) the same vehicle hovering with its MAVLink endpoint on two UDP links (default streams,
    to sockets of the benchmark's own), as a fleet runs it.
Prints simulated seconds per wall second for each (median of the repeats) and the ratios to (a).
Target (the performance issue's): (c)/(a) >= 0.5; exit 1 if missed.
"""

from __future__ import annotations

import argparse
import statistics
import time

from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import build_vehicle
from mavfleet.tools.bench.bare import PHYSICS_RATE_HZ, bare_jsbsim
from mavfleet.tools.bench.fleet import gcs_sink
from mavfleet.tools.demo import fly_square

TARGET_RATIO = 0.5


def full_vehicle(airframe: str) -> tuple[float, float]:
    """(simulated s per wall s, simulated s) of the whole square flight."""
    result = fly_square(airframe)
    return result.flight_s / result.wall_s, result.flight_s


def vehicle_with_endpoint(airframe: str, sim_seconds: float = 20.0) -> float:
    """Simulated s per wall s of a hovering vehicle ticked with its MAVLink endpoint on UDP."""
    sink = gcs_sink()
    cfg = FleetConfig(count=1, airframe=airframe, first_instance=202, gcs_remote_port=sink.getsockname()[1])
    mv = build_vehicle(cfg, 202)
    try:
        v = mv.vehicle
        rate = int(v.params["IMU_GYRO_RATEMAX"])
        for _ in range(rate * 12):
            mv.tick()
        v.arm()
        v.takeoff(5.0)
        for _ in range(rate * 6):
            mv.tick()
        ticks = round(sim_seconds * rate)
        t0 = time.perf_counter()
        for _ in range(ticks):
            mv.tick()
        return sim_seconds / (time.perf_counter() - t0)
    finally:
        mv.close()
        sink.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--airframe", default="quad_x")
    args = ap.parse_args(argv)
    bare, full, linked = [], [], []
    flight_s = 0.0
    for _ in range(args.repeats):
        bare.append(bare_jsbsim(args.airframe, 40.0))
        speed, flight_s = full_vehicle(args.airframe)
        full.append(speed)
        linked.append(vehicle_with_endpoint(args.airframe))
    a, b, c = statistics.median(bare), statistics.median(full), statistics.median(linked)
    print(f"vehicle benchmark: {args.airframe}, physics {PHYSICS_RATE_HZ} Hz, median of {args.repeats}")
    print(f"(a) bare JSBSim, constant rotor commands     : {a:7.1f} x real time  (runs: {_runs(bare)})")
    print(f"(b) vehicle flying the square ({flight_s:.0f} s)       : {b:7.1f} x real time  (runs: {_runs(full)})")
    print(f"(c) vehicle + MAVLink endpoint, hovering    : {c:7.1f} x real time  (runs: {_runs(linked)})")
    met = c / a >= TARGET_RATIO
    print(f"(b)/(a) = {b / a:.2f}; (c)/(a) = {c / a:.2f}, target >= {TARGET_RATIO}: {'met' if met else 'MISSED'}")
    return 0 if met else 1


def _runs(values: list[float]) -> str:
    return ", ".join(f"{x:.0f}" for x in values)


if __name__ == "__main__":
    raise SystemExit(main())
