"""Benchmark: the gray-box port's lockstep loop against our own autopilot in process.

    python -m mavfleet.tools.bench.hil [--seconds 20] [--repeats 3]

(a) a SimVehicle hovering: physics, sensors and our autopilot in one process;
(b) a HilVehicle (physics and sensors) serving PX4's simulator protocol on loopback TCP, flown by
    the example controller (tools/examples/px4_protocol_hover) in a process of its own, in lockstep:
    every sensor sample waits for its actuator controls.
Prints the wall time per simulated second of each (median of the repeats) and their ratio.
Target (the gray-box issue's): (b)/(a) <= 2; exit 1 if missed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from mavfleet.autopilot.mavlink.links import TcpServerLink
from mavfleet.sitl.hil import HilVehicle
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.sitl.vehicle import SimVehicle

TARGET_RATIO = 2.0


def in_process(seconds: float) -> float:
    """Wall s per simulated s of our autopilot hovering."""
    v = SimVehicle("quad_x", seed=1, trace=False)
    v.wait_ready()
    v.arm()
    v.takeoff(2.0)
    v.run(5.0)
    t0 = time.perf_counter()
    v.run(seconds)
    return (time.perf_counter() - t0) / seconds


def over_tcp(seconds: float) -> float:
    """Wall s per simulated s of the lockstep loop with the example controller in another process."""
    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    port = link._server.getsockname()[1]
    hil = HilVehicle(QuadrotorSim("quad_x", seed=1), 1, link)
    controller = subprocess.Popen(
        [sys.executable, "-m", "mavfleet.tools.examples.px4_protocol_hover", "--port", str(port),
         "--seconds", str(seconds + 6.0)], stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        warm, total = 5 * 250, round((seconds + 5) * 250)
        t0 = None
        while hil.stats.steps < total:
            hil.tick()
            if hil.stats.steps == warm and t0 is None:
                t0 = time.perf_counter()
            if controller.poll() is not None:
                raise RuntimeError("the example controller ended early")
        return (time.perf_counter() - t0) / seconds
    finally:
        controller.terminate()
        controller.wait(timeout=10)
        hil.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds measured per run")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    a_runs = [in_process(args.seconds) for _ in range(args.repeats)]
    b_runs = [over_tcp(args.seconds) for _ in range(args.repeats)]
    a, b = statistics.median(a_runs), statistics.median(b_runs)
    met = b / a <= TARGET_RATIO
    print(f"gray-box benchmark: quad_x hovering, {args.seconds:g} s simulated, median of {args.repeats}")
    print(f"(a) our autopilot, in process          : {a * 1e3:6.1f} ms wall per simulated s ({1 / a:.0f}x)")
    print(f"(b) external controller, lockstep TCP  : {b * 1e3:6.1f} ms wall per simulated s ({1 / b:.0f}x)")
    print(f"(b)/(a) = {b / a:.2f}, target <= {TARGET_RATIO}: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
