"""Benchmark: the gray-box port's lockstep loop against our own autopilot in process.

    python -m mavfleet.tools.bench.hil [--seconds 20] [--repeats 3]

(a) a SimVehicle hovering: physics, sensors and our autopilot in one process;
(b) a HilVehicle (physics and sensors) serving PX4's simulator protocol on loopback TCP, flown by
    the example controller (tools/examples/px4_protocol_hover) in a process of its own, in lockstep:
    every sensor sample waits for its actuator controls, as a lockstep fleet waits for them
    (HilVehicle.step_in_lockstep: the link polled for 0.2 ms, then select);
(c) the same port answered by a controller that computes nothing (fixed controls, sent back as soon as
    a sample arrives, with no parsing): the cost of the port and the round trip alone, the floor (b)
    could reach with a controller that costs nothing (PX4's C++ modules come close);
(d) an ArduPilotJsonVehicle serving ArduPilot's JSON interface on loopback UDP, flown by the example controller
    (tools/examples/ardupilot_json_hover) in a process of its own, in lockstep at 1000 frames per simulated second
    (one physics step each, as ArduCopter with SIM_RATE_HZ 1000);
(e) the JSON port answered by a controller that computes nothing (a fixed servo packet for each answer, not
    parsed): the JSON port's floor, what ArduCopter's own loop adds to it aside.
Prints the wall time per simulated second of each (median of the repeats) and the ratios to (a).
Targets: (b)/(a) <= 2 (the gray-box issue's), and (e) <= 0.5 s wall per simulated s (ArduPilot's issue): ArduCopter
at SIM_RATE_HZ 1000 and real time has a millisecond a frame, and the port's floor leaves it at least half of it for
its own loop. Exit 1 if one is missed.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import subprocess
import sys
import time

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink.links import TcpServerLink
from mavfleet.sitl.ardupilot_json import ArduPilotJsonVehicle, servo_packet
from mavfleet.sitl.hil import HilVehicle
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.sitl.vehicle import SimVehicle

TARGET_RATIO = 2.0
TARGET_JSON_S_PER_S = 0.5
CONNECT_TIMEOUT_S = 30.0  # the controller's process starting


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


def answer_at_once(port: int) -> None:
    """(c)'s controller: a HEARTBEAT, then one fixed HIL_ACTUATOR_CONTROLS for whatever arrives, until the end."""
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    sock.sendall(mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE).pack(mav))
    controls = mav.hil_actuator_controls_encode(0, [0.41] * 4 + [0.0] * 12, 128, 1).pack(mav)
    while sock.recv(65536):
        sock.sendall(controls)


def answer_json(port: int) -> None:
    """(e)'s controller: a fixed servo packet (the next frame count) for each answer, until the port goes quiet."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(5.0)
    frame = 0
    try:
        while True:
            sock.sendto(servo_packet(frame, [1644] * 4), ("127.0.0.1", port))
            sock.recv(4096)
            frame += 1
    except (TimeoutError, OSError):
        return


def over_json(seconds: float, null: bool = False) -> float:
    """Wall s per simulated s of the JSON port's lockstep with the example controller (or (e)'s) in another
    process."""
    v = ArduPilotJsonVehicle(QuadrotorSim("quad_x", seed=1), 1, ("127.0.0.1", 0))
    example = "mavfleet.tools.examples.ardupilot_json_hover"
    return _timed(v, v.local[1], seconds, "--answer-json" if null else None, example)


def over_tcp(seconds: float, null: bool = False) -> float:
    """Wall s per simulated s of the lockstep loop with the example controller (or (c)'s) in another process."""
    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    hil = HilVehicle(QuadrotorSim("quad_x", seed=1), 1, link)
    example = "mavfleet.tools.examples.px4_protocol_hover"
    return _timed(hil, link._server.getsockname()[1], seconds, "--answer" if null else None, example)


def _timed(vehicle, port: int, seconds: float, null_option: str | None, example: str) -> float:
    """A simulator port's vehicle stepped as a lockstep fleet steps it (step_in_lockstep), its controller in another
    process (this module's null one with null_option, else the example), timed after 5 s of warm-up."""
    command = ["-m", "mavfleet.tools.bench.hil", null_option, str(port)] if null_option else \
        ["-m", example, "--port", str(port), "--seconds", str(seconds + 6)]  # fmt: skip
    controller = subprocess.Popen([sys.executable, *command], stdout=subprocess.DEVNULL)
    try:
        warm, total = 5 * 250, round((seconds + 5) * 250)
        t0 = None
        while vehicle.stats.steps < total:
            vehicle.step_in_lockstep(CONNECT_TIMEOUT_S)
            if vehicle.stats.steps == warm:
                t0 = time.perf_counter()
            if vehicle.stats.steps % 1000 == 0 and controller.poll() is not None:  # a syscall: not on every step
                raise RuntimeError("the controller ended early")
        if vehicle.lost:
            raise RuntimeError("the controller was lost during the run")
        return (time.perf_counter() - t0) / seconds
    finally:
        controller.terminate()
        controller.wait(timeout=10)
        vehicle.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds measured per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--answer", type=int, default=None, metavar="PORT", help=argparse.SUPPRESS)  # (c)'s controller
    ap.add_argument("--answer-json", type=int, default=None, metavar="PORT", help=argparse.SUPPRESS)  # (e)'s
    args = ap.parse_args(argv)
    if args.answer is not None:
        answer_at_once(args.answer)
        return 0
    if args.answer_json is not None:
        answer_json(args.answer_json)
        return 0
    a_runs = [in_process(args.seconds) for _ in range(args.repeats)]
    b_runs = [over_tcp(args.seconds) for _ in range(args.repeats)]
    c_runs = [over_tcp(args.seconds, null=True) for _ in range(args.repeats)]
    d_runs = [over_json(args.seconds) for _ in range(args.repeats)]
    e_runs = [over_json(args.seconds, null=True) for _ in range(args.repeats)]
    a, b, c, d, e = (statistics.median(runs) for runs in (a_runs, b_runs, c_runs, d_runs, e_runs))
    met = b / a <= TARGET_RATIO and e <= TARGET_JSON_S_PER_S
    print(f"gray-box benchmark: quad_x hovering, {args.seconds:g} s simulated, median of {args.repeats}")
    print(f"(a) our autopilot, in process          : {a * 1e3:6.1f} ms wall per simulated s ({1 / a:.0f}x)")
    print(f"(b) external controller, lockstep TCP  : {b * 1e3:6.1f} ms wall per simulated s ({1 / b:.0f}x)")
    print(f"(c) a controller that computes nothing : {c * 1e3:6.1f} ms wall per simulated s ({1 / c:.0f}x), "
          f"(c)/(a) = {c / a:.2f}: the port and the round trip alone")  # fmt: skip
    print(f"(d) ArduPilot's JSON port, example     : {d * 1e3:6.1f} ms wall per simulated s ({1 / d:.0f}x), "
          "1000 frames a second")  # fmt: skip
    print(f"(e) the JSON port, a null controller   : {e * 1e3:6.1f} ms wall per simulated s ({1 / e:.0f}x), "
          f"(e)/(a) = {e / a:.2f}: the JSON port and its round trips alone")  # fmt: skip
    print(f"(b)/(a) = {b / a:.2f}, target <= {TARGET_RATIO}: {'met' if b / a <= TARGET_RATIO else 'MISSED'}")
    verdict = "met" if e <= TARGET_JSON_S_PER_S else "MISSED"
    print(f"(e) = {e:.3f} s wall per simulated s, target <= {TARGET_JSON_S_PER_S}: {verdict}; "
          f"(d)/(a) = {d / a:.2f}, (e)/(a) = {e / a:.2f}")  # fmt: skip
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
