"""Benchmark: what the world's collision checks add to a vehicle's step, with 20 actors in the scene.

    python -m mavfleet.tools.bench.world [--vehicles 4] [--seconds 10] [--repeats 3]

(a) --vehicles SimVehicles hovering at 3 m, 3 m apart, stepped in lockstep: microseconds per vehicle-tick;
(b) the same vehicles (same seeds) in a world of 20 actors: 10 static (pillars, boxes, ellipsoids), 10
    kinematic (boxes and balls crossing the field), none touching a vehicle, several passing within
    2-4 m of one: the broad phase, the per-tick close check and the actors' motion all run;
(c) for scale: one vehicle pressed against a wall, where the contact hook runs every physics step.
Prints the medians, (b) - (a) as a share of (a), and the contact's cost. Target (the world issue's):
(b) - (a) <= 10 % of (a); exit 1 if missed.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import time

from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, LocalTangentPlane
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.world import World, parse_actor

TARGET_SHARE = 0.10


def actors() -> list:
    """20 actors about a row of vehicles along east at north 0: none in reach, several passing near."""
    rows = []
    for k in range(10):
        shape = ({"shape": "capsule", "radius_m": 0.3, "length_m": 5.0}, {"shape": "box", "size_m": [1.0, 2.0, 3.0]},
                 {"shape": "ellipsoid", "radii_m": [0.8, 0.5, 0.5]})[k % 3]  # fmt: skip
        rows.append({"name": f"static{k}", **shape, "position_ned_m": [4.0 + 2.0 * (k % 2), 3.0 * k - 3.0, -2.0],
                     "yaw_deg": 15.0 * k})  # fmt: skip
    for k in range(10):
        shape = {"shape": "box", "size_m": [0.6, 0.6, 0.6]} if k % 2 else {"shape": "ellipsoid", "radii_m": [0.4] * 3}
        rows.append({"name": f"mover{k}", **shape, "kind": "kinematic", "waypoints": [
            {"t_s": 0.0, "position_ned_m": [-6.0, 2.0 * k, -3.0]},
            {"t_s": 40.0, "position_ned_m": [-2.5, 2.0 * k + 1.5, -3.0]},
            {"t_s": 80.0, "position_ned_m": [-6.0, 2.0 * k, -3.0]}]})  # fmt: skip
    return [parse_actor(r, f"actor[{i}].") for i, r in enumerate(rows)]


def fleet(n: int) -> list[SimVehicle]:
    frame = LocalTangentPlane(PX4_DEFAULT_HOME)
    vehicles = [
        SimVehicle("quad_x", home=frame.to_geodetic(0.0, 3.0 * k, 0.0), seed=k + 1, trace=False) for k in range(n)
    ]
    for v in vehicles:
        v.wait_ready()
        v.arm()
        v.takeoff(3.0)
    for _ in range(round(8.0 * 250)):
        for v in vehicles:
            v.tick()
    return vehicles


def per_tick_us(vehicles: list[SimVehicle], seconds: float, world: World | None) -> float:
    ticks = round(seconds * 250)
    gc.collect()
    t0 = time.perf_counter()
    for _ in range(ticks):
        if world is not None:
            world.step(vehicles[0].sim.time_us)
        for v in vehicles:
            v.tick()
    return (time.perf_counter() - t0) / ticks / len(vehicles) * 1e6


def contact_us(seconds: float) -> float:
    """One vehicle flown into a wall at 0.3 m/s and held against it: us per vehicle-tick in contact."""
    v = fleet(1)[0]
    wall = parse_actor({"name": "wall", "shape": "box", "size_m": [0.4, 4.0, 6.0], "position_ned_m": [1.0, 0.0, -3.0]},
                       "actor[0].")  # fmt: skip
    world = World([wall], PX4_DEFAULT_HOME, v.sim.airframe.gear_depth_m)
    world.add_vehicle(1, v.sim, v.crash)
    for _ in range(round(4.0 * 250)):  # pressed on at 0.3 m/s: below the crash speed
        world.step(v.sim.time_us)
        v.set_velocity_ned(0.3, 0.0, 0.0)
        v.tick()
    if not world.vehicles[0].touching:
        raise RuntimeError("the vehicle is not against the wall: the contact case measures nothing")
    ticks = round(seconds * 250)
    t0 = time.perf_counter()
    for _ in range(ticks):
        world.step(v.sim.time_us)
        v.set_velocity_ned(0.3, 0.0, 0.0)
        v.tick()
    return (time.perf_counter() - t0) / ticks * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds measured per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    bare, placed = fleet(args.vehicles), fleet(args.vehicles)
    world = World(actors(), PX4_DEFAULT_HOME, placed[0].sim.airframe.gear_depth_m)
    for k, v in enumerate(placed):
        world.add_vehicle(k + 1, v.sim, v.crash)
    a_runs, b_runs = [], []
    for _ in range(args.repeats):  # interleaved: the machine's noise falls on both
        a_runs.append(per_tick_us(bare, args.seconds, None))
        b_runs.append(per_tick_us(placed, args.seconds, world))
    if world.events:
        raise RuntimeError(f"a vehicle touched an actor: {world.events[0]}; the scene must leave them clear")
    a, b = statistics.median(a_runs), statistics.median(b_runs)
    c = contact_us(args.seconds / 2)
    share = (b - a) / a
    met = share <= TARGET_SHARE
    print(f"world benchmark: {args.vehicles} quad_x hovering, {len(world.actors)} actors (10 static, 10 kinematic), "
          f"{args.seconds:g} s simulated, median of {args.repeats}")  # fmt: skip
    print(f"(a) no world                  : {a:6.1f} us per vehicle-tick")
    print(f"(b) 20 actors, none touching  : {b:6.1f} us per vehicle-tick: +{b - a:.1f} us, {share:.1%} of (a)")
    print(f"(c) a vehicle against a wall  : {c:6.1f} us per vehicle-tick (the contact hook on every physics step)")
    print(f"collision checks {share:.1%} of the step, target <= {TARGET_SHARE:.0%}: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
