"""The single-vehicle demo: takeoff, a waypoint square reached at rest, landing; a summary table."""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

from mavfleet.autopilot import FlightMode
from mavfleet.sitl.flight_checks import square
from mavfleet.sitl.vehicle import SimVehicle


@dataclass
class WaypointResult:
    index: int
    target_ned_m: tuple[float, float, float]
    time_s: float
    error_m: float
    speed_m_s: float


@dataclass
class DemoResult:
    airframe: str
    estimator: str
    takeoff_s: float
    waypoints: list[WaypointResult]
    max_tilt_deg: float
    land_point_ned_m: tuple[float, float, float]
    land_error_m: float
    flight_s: float
    wall_s: float
    disarmed: bool


def fly_square(
    airframe: str = "quad_x", side_m: float = 10.0, altitude_m: float = 5.0, seed: int = 1, estimator: str = "ekf"
) -> DemoResult:
    wall0 = time.perf_counter()
    v = SimVehicle(airframe, seed=seed, estimator=estimator)
    v.wait_ready()
    t_start = v.time_s
    v.arm()
    v.takeoff(altitude_m)
    takeoff_s = v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=30.0)
    items = square(side_m, altitude_m)
    v.fly_mission(items)
    mission = v.autopilot.commander.mission_task
    results: list[WaypointResult] = []

    def record_reached() -> bool:
        while len(results) < len(mission.progress.reached):
            r = mission.progress.reached[len(results)]
            target = items[r.index].position_ned_m
            p = v.truth_local()
            err = math.dist(p, target)
            results.append(WaypointResult(r.index + 1, target, r.time_s - t_start, err, v.truth.speed_m_s))
        return mission.progress.finished

    v.run_until(record_reached, timeout_s=120.0)
    land_xy = v.truth_local()[:2]
    v.land()
    v.run_until(lambda: not v.armed, timeout_s=60.0)
    v.run(1.0)
    p = v.truth_local()
    tilt = max(v.trace.tilt) if v.trace else math.nan
    return DemoResult(
        airframe,
        estimator,
        takeoff_s,
        results,
        math.degrees(tilt),
        p,
        math.hypot(p[0] - land_xy[0], p[1] - land_xy[1]),
        v.time_s - t_start,
        time.perf_counter() - wall0,
        not v.armed,
    )


def print_result(r: DemoResult) -> None:
    print(f"mavfleet demo: {r.airframe}, estimator {r.estimator}, square mission in lockstep")
    print(f"takeoff to altitude in {r.takeoff_s:.1f} s")
    print(f"{'wp':>3} {'target N,E,D (m)':>22} {'t (s)':>7} {'error (m)':>10} {'speed (m/s)':>12}")
    for w in r.waypoints:
        n, e, d = w.target_ned_m
        print(f"{w.index:>3} {n:7.1f},{e:6.1f},{d:6.1f} {w.time_s:7.1f} {w.error_m:10.3f} {w.speed_m_s:12.3f}")
    n, e, d = r.land_point_ned_m
    print(f"max tilt {r.max_tilt_deg:.1f} deg")
    print(
        f"landed at N {n:.2f} E {e:.2f} D {d:.2f} m, {r.land_error_m:.2f} m from the land point; disarmed: {r.disarmed}"
    )
    print(f"flight {r.flight_s:.1f} s simulated in {r.wall_s:.1f} s wall ({r.flight_s / r.wall_s:.0f}x real time)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="mavfleet demo", description=__doc__)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--airframe", default="quad_x", help="shipped airframe name or folder (default quad_x)")
    ap.add_argument("--side", type=float, default=10.0, help="square side (m)")
    ap.add_argument("--altitude", type=float, default=5.0, help="flight altitude above home (m)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--estimator", choices=("ekf", "truth"), default="ekf")


def run(args: argparse.Namespace) -> int:
    print_result(fly_square(args.airframe, args.side, args.altitude, args.seed, args.estimator))
    return 0
