"""A fleet worker's vehicles in one process, flown to a hover, and stepped as the worker steps them.

    fleet, poller, close = hovering_fleet(32, first_instance=120)
    us = run(fleet, poller, 1.0)   # microseconds per vehicle-tick over 1 s of simulated time
    close()

The tick bench times them; tools.bench.instructions counts their instructions under callgrind.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

from mavfleet.autopilot.mavlink.links import ReadinessPoller
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import build_vehicle
from mavfleet.sitl.mavlink_vehicle import tick_all
from mavfleet.tools.bench.fleet import gcs_sink


def hovering_fleet(n: int, first_instance: int) -> tuple[list, ReadinessPoller, Callable[[], None]]:
    """n fleet vehicles as a worker builds them (MAVLink endpoints on UDP to sockets of the benchmark's own), flown
    to a 5 m hover and frozen out of the garbage collector's passes: the vehicles, their poller, and a function
    that closes them all."""
    sink = gcs_sink()
    cfg = FleetConfig(count=n, first_instance=first_instance, gcs_remote_port=sink.getsockname()[1])
    fleet = [build_vehicle(cfg, i) for i in cfg.instances()]
    poller = ReadinessPoller([link for v in fleet for link in v.udp_links()])

    def close() -> None:
        poller.close()
        for v in fleet:
            v.close()
        sink.close()

    try:
        run(fleet, poller, 12.0)
        for v in fleet:
            v.vehicle.arm()
            v.vehicle.takeoff(5.0)
        run(fleet, poller, 8.0)
    except BaseException:
        close()
        raise
    gc.collect()
    gc.freeze()
    return fleet, poller, close


def run(fleet, poller: ReadinessPoller, seconds: float) -> float:
    """Step every vehicle for `seconds` of simulated time, as sitl.fleet.run_worker does (one poll, then
    sitl.mavlink_vehicle.tick_all); microseconds per vehicle-tick."""
    ticks = round(seconds * fleet[0].control_rate_hz)
    t0 = time.perf_counter_ns()
    for _ in range(ticks):
        poller.poll()
        failed = tick_all(fleet)
        if failed:
            raise next(iter(failed.values()))
    return (time.perf_counter_ns() - t0) / ticks / len(fleet) / 1000
