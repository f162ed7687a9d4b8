"""A flying vehicle's control tick leaves nothing behind for Python's garbage collector to walk.

Tuples and lists live in the collector's youngest generation until its next pass, and each pass walks
all of them: a fleet worker whose vehicles kept a tuple per IMU row and per stored estimator state made
every pass walk ~20,000 of them, a 4 ms pause in a 32-vehicle worker (more than a control period).
"""

from __future__ import annotations

import gc

from mavfleet.autopilot.estimator.position import HISTORY, PositionEstimator
from mavfleet.autopilot.hal import GpsSample
from mavfleet.autopilot.mavlink import MemoryLink
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle
from mavfleet.sitl.vehicle import SimVehicle

TICKS = 500  # 2 s at 250 Hz: past a refill of every sensor block, and past a full estimator history


def test_a_flying_vehicle_leaves_no_tracked_objects_behind_tick_after_tick() -> None:
    link, peer = MemoryLink.pair("vehicle", "gcs")
    v = MavlinkVehicle(SimVehicle("quad_x", seed=3, trace=False), 1, [link], strict_handlers=True)
    for _ in range(250 * 10):
        v.tick()
    v.vehicle.arm()
    v.vehicle.takeoff(3.0)
    for _ in range(250 * 4):
        v.tick()
        peer.receive()
    gc.collect()
    gc.disable()
    try:
        before = len(gc.get_objects(0))
        for _ in range(TICKS):
            v.tick()
            peer.receive()
        young = len(gc.get_objects(0)) - before
    finally:
        gc.enable()
    assert v.vehicle.truth.position_ned_m[2] < -2.0  # it flew
    # what is left is the vehicle's current values (setpoints, samples), not one object per tick
    assert young < TICKS // 5, f"{young} tracked objects left behind in {TICKS} ticks"


def test_the_estimator_fuses_a_late_fix_against_the_state_stored_at_its_time_of_validity() -> None:
    est = PositionEstimator()
    est.valid = True
    q, level = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, -9.80665)
    assert est._state_at(123) == [123, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # nothing stored: the state now
    for k in range(HISTORY + 150):  # past a full history: the oldest states are dropped
        est.v[0] = float(k)  # a marker of the tick
        est.predict(1000 * k, q, level, 0.0)
    assert est._state_at(1000 * 300) == [300_000, 0.0, 0.0, 0.0, 300.0, 0.0, 0.0]
    assert est._state_at(1000 * 300 + 999)[0] == 300_000  # the newest at or before the time asked
    assert est._state_at(10**9)[0] == 1000 * (HISTORY + 149)
    assert est._state_at(0)[0] == 1000 * 150  # older than any kept: the oldest kept
    est.frame = LocalTangentPlane(GeodeticPoint(47.0, 8.0, 400.0))
    fix = GpsSample(10**9, 47.0, 8.0, 400.0, (5.0, 6.0, 7.0), 1.0, 1.5, 3, 14)
    est.reset_horizontal(fix)  # a reset to GPS forgets the history
    assert est._state_at(42) == [42, 0.0, 0.0, 0.0, 5.0, 6.0, 0.0]
