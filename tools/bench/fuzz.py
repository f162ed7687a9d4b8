"""Fuzz every port of a hovering vehicle, and the formation plan port: nothing crashes, nothing hangs.

    python -m mavfleet.tools.bench.fuzz [--frames 1000000] [--ports api,gcs,tcp,plan] [--seed 1]

A real SITL vehicle (JSBSim, the autopilot, its MAVLink endpoint on real loopback sockets) takes
off to 5 m and hovers; then `--frames` datagrams (TCP: chunks) of `mavfleet.tools.fuzz` go to one
port, 16 between control ticks, while an observer on the API link watches. Handlers run strict
(an exception in one ends the run). Per port it prints the frames the endpoint absorbed per
second (wall), the worst gap between heartbeats (simulation time; target < 1.5 x the 1 s period),
the hover drift (ground truth; target < 0.5 m), and the drops SYS_STATUS reports. The plan port is
a formation agent's UdpPlanBus: it must count what it drops and still take a good plan after.

The test suite runs the same with 10^4 frames per port (tests/autopilot/mavlink/test_fuzz.py); 10^6 is
this soak. Exits 1 when a target is missed or anything raised.
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from mavfleet.tools.fuzz import FuzzInput

PER_TICK = 16
HEARTBEAT_PERIOD_S = 1.0
MAX_GAP_S = 1.5 * HEARTBEAT_PERIOD_S
MAX_DRIFT_M = 0.5
PLAN_BASE_PORT = 15900
INSTANCE = {"api": 140, "gcs": 141, "tcp": 142}
TCP_BASE = 5900


@dataclass
class FuzzResult:
    port: str
    frames: int
    wall_s: float
    worst_gap_s: float = 0.0
    drift_m: float = 0.0
    dropped: int = 0  # the endpoint's count (SYS_STATUS errors_comm carries it, capped at 65535)
    notes: list[str] = field(default_factory=list)

    @property
    def rate(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def ok(self) -> bool:
        return self.worst_gap_s < MAX_GAP_S and self.drift_m < MAX_DRIFT_M and not self.notes


def fuzz_vehicle_port(port: str, frames: int, seed: int = 1, instance: int | None = None) -> FuzzResult:
    """Fuzz one of a hovering vehicle's ports ("api", "gcs", "tcp") with `frames` inputs (instance: its ports)."""
    from pymavlink.dialects.v20 import common as M

    from mavfleet.sitl.fleet_config import FleetConfig
    from mavfleet.sitl.fleet_vehicles import build_vehicle

    instance = INSTANCE[port] if instance is None else instance
    cfg = FleetConfig(
        count=1, first_instance=instance, tcp_base=TCP_BASE, state_dir=tempfile.mkdtemp(), strict_handlers=True
    )  # a handler exception is a finding, not a FAILED ack
    observer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    observer.bind(("127.0.0.1", cfg.api_ports(instance)[1]))
    observer.setblocking(False)
    v = build_vehicle(cfg, instance)
    sim = v.vehicle
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    beats: list[float] = []
    status: list = []

    def tick() -> None:
        v.tick()
        while True:
            try:
                data = observer.recv(65535)
            except BlockingIOError:
                return
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    beats.append(sim.sim.time_us * 1e-6)
                elif m.get_type() == "SYS_STATUS":
                    status.append(m)

    try:
        while sim.autopilot.commander.preflight_failures():
            tick()
        sim.arm()
        sim.takeoff(5.0)
        for _ in range(250 * 12):
            tick()
        hover = np.asarray(sim.truth_local())
        gen = FuzzInput(seed, target_sysid=v.sysid)
        send = _sender(port, cfg, instance)
        beats.clear()
        t0 = time.perf_counter()
        sent = 0
        worst_drift = 0.0
        for data, _kind in gen.take(frames):
            send(data)
            sent += 1
            if sent % PER_TICK == 0:
                tick()
                worst_drift = max(worst_drift, float(np.linalg.norm(np.asarray(sim.truth_local()) - hover)))
        for _ in range(250 * 2):  # what is still in flight, then two more heartbeats
            tick()
        wall = time.perf_counter() - t0
        gaps = np.diff(beats) if len(beats) > 1 else np.asarray([math.inf])
        result = FuzzResult(port, sent, wall, float(gaps.max()), worst_drift)
        result.dropped = v.endpoint.stats.dropped
        if not status or status[-1].errors_comm == 0:  # SYS_STATUS says so too (its uint16 caps at 65535)
            result.notes.append("SYS_STATUS reported no dropped frames")
        return result
    finally:
        v.close()
        observer.close()


def _sender(port: str, cfg, instance: int):
    if port == "tcp":
        s = socket.create_connection(("127.0.0.1", TCP_BASE + instance))
        s.setblocking(True)
        return s.sendall
    target = ("127.0.0.1", cfg.api_ports(instance)[0] if port == "api" else cfg.gcs_local_base + instance)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    return lambda data: s.sendto(data, target)


def fuzz_plan_port(frames: int, seed: int = 1, base_port: int = PLAN_BASE_PORT) -> FuzzResult:
    """Fuzz a formation agent's plan port; a good plan must still get through afterwards."""
    from mavfleet.formation.plans import PlanMessage, UdpPlanBus

    bus = UdpPlanBus([1], [1, 2], base_port=base_port)
    peer = UdpPlanBus([2], [1, 2], base_port=base_port)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", base_port + 1)
    gen = FuzzInput(seed, target_sysid=1, source_sysid=2)
    t0 = time.perf_counter()
    try:
        for k, (data, _kind) in enumerate(gen.take(frames)):
            s.sendto(data, target)
            if k % PER_TICK == 0:
                bus.poll(k * 0.004)
        bus.poll(frames * 0.004)
        wall = time.perf_counter() - t0
        result = FuzzResult("plan", frames, wall, dropped=bus.bad_frames + bus.malformed + bus.foreign)
        good = PlanMessage(2, 123, 2, 1.0, tuple(float(i) for i in range(10)), np.ones((20, 2)))
        peer.publish(good, 0.0)
        time.sleep(0.05)
        got = bus.poll(1.0)
        if not any(p.agent == 2 and p.time_us == 123 for p in got):
            result.notes.append("a good plan did not get through after the fuzz")
        if result.dropped == 0:
            result.notes.append("the plan bus counted no dropped input")
        return result
    finally:
        bus.close()
        peer.close()
        s.close()


def run(port: str, frames: int, seed: int) -> FuzzResult:
    return fuzz_plan_port(frames, seed) if port == "plan" else fuzz_vehicle_port(port, frames, seed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mavfleet.tools.bench.fuzz", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--ports", default="api,gcs,tcp,plan")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    ok = True
    for port in args.ports.split(","):
        try:
            r = run(port, args.frames, args.seed)
        except Exception as exc:  # noqa: BLE001 - a crash is the finding: report it and fail
            print(f"{port}: CRASHED after some frames: {type(exc).__name__}: {exc}", flush=True)
            ok = False
            continue
        ok &= r.ok
        gap = "" if port == "plan" else (f"; worst heartbeat gap {r.worst_gap_s:.2f} s (target < {MAX_GAP_S:g}), "
                                         f"hover drift {r.drift_m:.3f} m (target < {MAX_DRIFT_M:g})")  # fmt: skip
        print(f"{port}: {r.frames} frames in {r.wall_s:.1f} s, {r.rate:,.0f} frames/s absorbed, {r.dropped} dropped "
              f"and counted{gap}; {'met' if r.ok else 'MISSED: ' + '; '.join(r.notes)}", flush=True)  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
