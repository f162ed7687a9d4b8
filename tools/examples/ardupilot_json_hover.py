"""A minimal flight controller on ArduPilot's JSON simulator interface: hover at 2 m over the start.

    mavfleet sitl --hil ardupilot &            # instance 0 listens on UDP 9002
    python -m mavfleet.tools.examples.ardupilot_json_hover [--port 9002] [--seconds 20]

It is what ArduPilot SITL (`--model JSON`) does in miniature: it sends a servo packet per frame (magic 18458,
the frame rate, a frame count, sixteen PWM values in us), waits for the JSON state that answers it, and sends
the next; an answer that does not come within a second gets the same frame again, as ArduPilot re-sends it.
On the state (the ground truth: NED position and velocity, Euler angles, body rates) a position and altitude PID
and a level attitude PD make the collective thrust and the torques, mixed as px4_protocol_hover mixes them
(ArduCopter's quad X motor order is PX4's: 1 front right, 2 rear left, 3 front left, 4 rear right) into pulses
of 1000..2000 us.

The gains are for quad_x (1.4 kg, 8.3 N per rotor at full output); units are SI, NED and body FRD.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import time
from dataclasses import dataclass

from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.sitl.ardupilot_json import JSON_PORT_BASE, PWM_MAX_US, PWM_MIN_US, servo_packet
from mavfleet.tools.examples.px4_protocol_hover import HoverGains, mix

FRAME_RATE_HZ = 1000
RESEND_AFTER_S = 1.0  # ArduPilot re-sends its frame after a second without an answer
GIVE_UP_AFTER_S = 30.0  # wall seconds without any answer before fly() stops, where ArduPilot waits forever


@dataclass
class JsonHoverGains(HoverGains):
    """px4_protocol_hover's altitude and attitude gains, and a horizontal hold on the state's position."""

    integrate_within_m: float = 0.3  # the height error is integrated only this close to the target
    kp_xy: float = 0.12  # rad of tilt per m
    kd_xy: float = 0.2  # rad of tilt per m/s
    max_tilt_rad: float = 0.25


class JsonHoverController:
    """`step(state)` (the JSON answer, parsed) gives the four motor pulses (us)."""

    def __init__(self, gains: JsonHoverGains | None = None) -> None:
        self.g = gains or JsonHoverGains()
        self.integral = 0.0
        self.hold_ne: tuple[float, float] | None = None  # where it stood at its first state
        self.last_s: float | None = None

    def step(self, state: dict) -> list[int]:
        t = state["timestamp"]
        dt = 1.0 / FRAME_RATE_HZ if self.last_s is None else max(1e-4, t - self.last_s)
        self.last_s = t
        n, e, d = state["position"]
        vn, ve, vd = state["velocity"]
        roll, pitch, yaw = state["attitude"]
        p, q, r = state["imu"]["gyro"]
        g = self.g
        if self.hold_ne is None:
            self.hold_ne = (n, e)
        err = g.altitude_m + d  # up error: the target height above the start minus the height (-d)
        if abs(err) < g.integrate_within_m:  # no wind-up on the climb
            self.integral = max(-2.0, min(2.0, self.integral + err * dt))
        acc = g.kp_z * err + g.kd_z * vd + g.ki_z * self.integral
        thrust = g.hover_thrust * (1.0 + acc / GRAVITY) / max(0.5, math.cos(roll) * math.cos(pitch))
        # horizontal hold: a tilt toward the start (pitch down to go north, roll right to go east), in the body's axes
        an = -g.kp_xy * (n - self.hold_ne[0]) - g.kd_xy * vn
        ae = -g.kp_xy * (e - self.hold_ne[1]) - g.kd_xy * ve
        cy, sy = math.cos(yaw), math.sin(yaw)
        pitch_sp = _clamp(-(cy * an + sy * ae), g.max_tilt_rad)
        roll_sp = _clamp(-sy * an + cy * ae, g.max_tilt_rad)
        roll_t = g.kp_att * (roll_sp - roll) - g.kd_att * p
        pitch_t = g.kp_att * (pitch_sp - pitch) - g.kd_att * q
        yaw_t = -g.kd_yaw * r
        span = PWM_MAX_US - PWM_MIN_US
        return [round(PWM_MIN_US + span * out) for out in mix(thrust, roll_t, pitch_t, yaw_t)]


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


def fly(host: str = "127.0.0.1", port: int = JSON_PORT_BASE, seconds: float = 20.0,
        gains: JsonHoverGains | None = None, give_up_after_s: float = GIVE_UP_AFTER_S) -> dict:  # fmt: skip
    """Hover for `seconds` of physics time; returns the last state. Raises TimeoutError when the simulator sends
    nothing for `give_up_after_s` wall seconds (it never came, or it stopped before `seconds`)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(RESEND_AFTER_S)
    ctl = JsonHoverController(gains)
    pwm = [PWM_MIN_US] * 4
    frame = 0
    state: dict = {}
    start_s = None
    silent_since = time.monotonic()
    try:
        while True:
            packet = servo_packet(frame, pwm, FRAME_RATE_HZ)
            sock.sendto(packet, (host, port))
            try:
                data = sock.recv(4096)
            except TimeoutError:
                if time.monotonic() - silent_since >= give_up_after_s:
                    raise TimeoutError(f"no answer from the simulator at udp {host}:{port} "
                                       f"for {give_up_after_s:g} s") from None  # fmt: skip
                continue  # the same frame again
            silent_since = time.monotonic()
            state = json.loads(data)
            start_s = state["timestamp"] if start_s is None else start_s
            pwm = ctl.step(state)
            frame += 1
            if state["timestamp"] - start_s >= seconds:
                return state
    finally:
        sock.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=JSON_PORT_BASE)
    ap.add_argument("--seconds", type=float, default=20.0, help="physics seconds to hover")
    args = ap.parse_args(argv)
    try:
        state = fly(args.host, args.port, args.seconds)
    except TimeoutError as e:
        print(f"ardupilot_json_hover: {e}")
        return 1
    n, e, d = state["position"]
    print(f"hovered {args.seconds:g} s; at {-d:.2f} m, {math.hypot(n, e):.2f} m from the start")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
