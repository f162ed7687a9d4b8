"""Benchmark: a live fleet keeps ArduPilot's real time on its JSON ports.

    python -m mavfleet.tools.bench.json_live [--vehicles 2] [--workers 1] [--seconds 10]

ArduPilot SITL at speedup 1 sends a servo packet a millisecond (SIM_RATE_HZ 1000) and waits for each answer before
the next: a fleet that answers late slows ArduPilot's clock. This starts `mavfleet sitl --hil ardupilot` with
--vehicles vehicles in --workers worker processes (1: all in one, the hardest case) and as many controllers paced
as ArduPilot paces itself (frame k sent at its start + k ms, or as soon as the last answer came when late), each in
a thread of this process, and counts the frames each had answered per wall second.
Target: every controller at least 980 frames a second (98 % of real time); exit 1 if missed.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import threading
import time

from mavfleet.sitl.ardupilot_json import INSTANCE_PORT_STRIDE, JSON_PORT_BASE, servo_packet

FIRST_INSTANCE = 170  # JSON ports 10702..: clear of an ArduPilot SITL a developer runs and of the tests'
FRAME_S = 0.001
TARGET_FRAMES_S = 980.0
GCS_PORT = 19551  # the fleet's GCS link goes nowhere a user listens


def paced_controller(port: int, seconds: float, out: dict, key: int, ready: threading.Event) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    frame, answered = 0, 0
    while not ready.is_set():  # the fleet is up: its port answers
        sock.sendto(servo_packet(frame, [1000] * 4), ("127.0.0.1", port))
        try:
            sock.recv(4096)
            ready.set()
        except TimeoutError:
            pass
    frame = 1
    t0 = time.perf_counter()
    while (now := time.perf_counter()) - t0 < seconds:
        due = t0 + frame * FRAME_S
        if now < due:
            time.sleep(due - now)
        sock.sendto(servo_packet(frame, [1000] * 4), ("127.0.0.1", port))
        try:
            sock.recv(4096)
            answered += 1
            frame += 1
        except TimeoutError:
            continue  # ArduPilot sends the same frame again
    out[key] = answered / (time.perf_counter() - t0)
    sock.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=10.0, help="wall seconds measured")
    args = ap.parse_args(argv)
    fleet = subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--hil", "ardupilot",
                              "--count", str(args.vehicles), "--first-instance", str(FIRST_INSTANCE),
                              "--workers", str(args.workers), "--gcs-port", str(GCS_PORT)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)  # fmt: skip
    rates: dict[int, float] = {}
    try:
        threads = []
        for k in range(args.vehicles):
            port = JSON_PORT_BASE + INSTANCE_PORT_STRIDE * (FIRST_INSTANCE + k)
            ready = threading.Event()
            threads.append(threading.Thread(target=paced_controller, args=(port, args.seconds, rates, k, ready)))
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        fleet.terminate()
        fleet.wait(timeout=30)
    worst = min(rates.values())
    met = worst >= TARGET_FRAMES_S
    print(f"JSON ports, live: {args.vehicles} vehicles in {args.workers} worker(s), controllers paced at "
          f"{1 / FRAME_S:.0f} frames a second, {args.seconds:g} s")  # fmt: skip
    for k in sorted(rates):
        print(f"  vehicle {k + 1}: {rates[k]:7.1f} frames answered per wall s")
    print(f"slowest {worst:.1f}, target >= {TARGET_FRAMES_S:.0f}: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
