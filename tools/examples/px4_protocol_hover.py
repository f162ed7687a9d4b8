"""A minimal external flight controller on PX4's simulator protocol: hover at 2 m.

    mavfleet sitl --hil &                      # instance 0 listens on TCP 4560
    python -m mavfleet.tools.examples.px4_protocol_hover [--port 4560] [--seconds 20]

It is what PX4 SITL does in miniature, in plain Python on pymavlink: it connects to the simulator,
says HEARTBEAT, asks for HIL_STATE_QUATERNION (which it only prints), and answers every HIL_SENSOR
with HIL_ACTUATOR_CONTROLS. It estimates what it needs from HIL_SENSOR alone: attitude from the gyro
with the accelerometer's gravity as a slow correction, height from the barometer's pressure
altitude fused with the vertical acceleration. An altitude PID and a level attitude PD make the
collective thrust and the torques; a quad-X mixer (PX4's motor order: 1 front right, 2 rear left,
3 front left, 4 rear right) turns them into four motor outputs, with thrust ~ output^2.

The gains are for quad_x (1.4 kg, 8.3 N per rotor at full output); units are SI, body FRD.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.tools.examples.connection import SimulatorConnection


@dataclass
class HoverGains:
    altitude_m: float = 2.0
    hover_thrust: float = 0.41  # collective thrust fraction that holds the weight (quad_x: 0.414)
    kp_z: float = 2.0  # (m/s^2)/m
    kd_z: float = 2.5  # (m/s^2)/(m/s)
    ki_z: float = 0.5  # (m/s^2)/(m s)
    kp_att: float = 0.15  # thrust-fraction torque per rad
    kd_att: float = 0.04  # per rad/s
    kd_yaw: float = 0.3  # per rad/s of yaw rate


class HoverController:
    """State estimate and control law; `step(HIL_SENSOR)` gives the four motor outputs (0..1)."""

    def __init__(self, gains: HoverGains | None = None) -> None:
        self.g = gains or HoverGains()
        self.roll = self.pitch = 0.0
        self.z = self.vz = 0.0  # up from the first baro reading (m, m/s)
        self.ground_alt: float | None = None
        self.integral = 0.0
        self.last_us: int | None = None

    def step(self, s) -> list[float]:
        dt = 0.004 if self.last_us is None else max(1e-4, (s.time_usec - self.last_us) * 1e-6)
        self.last_us = s.time_usec
        self._estimate(s, dt)
        g = self.g
        err = g.altitude_m - self.z
        self.integral = max(-2.0, min(2.0, self.integral + err * dt))
        acc = g.kp_z * err - g.kd_z * self.vz + g.ki_z * self.integral
        thrust = g.hover_thrust * (1.0 + acc / GRAVITY) / max(0.5, math.cos(self.roll) * math.cos(self.pitch))
        roll_t = -g.kp_att * self.roll - g.kd_att * s.xgyro
        pitch_t = -g.kp_att * self.pitch - g.kd_att * s.ygyro
        yaw_t = -g.kd_yaw * s.zgyro
        return mix(thrust, roll_t, pitch_t, yaw_t)

    def _estimate(self, s, dt: float) -> None:
        # attitude: integrate the gyro (small angles), pull toward the accelerometer's gravity
        self.roll += s.xgyro * dt
        self.pitch += s.ygyro * dt
        acc_roll = math.atan2(-s.yacc, -s.zacc)
        acc_pitch = math.atan2(s.xacc, math.hypot(s.yacc, s.zacc))
        self.roll += 0.01 * (acc_roll - self.roll)
        self.pitch += 0.01 * (acc_pitch - self.pitch)
        # height: the vertical specific force (level approximation) predicts, the barometer corrects
        acc_up = -s.zacc * math.cos(self.roll) * math.cos(self.pitch) - GRAVITY
        self.z += self.vz * dt
        self.vz += acc_up * dt
        if s.fields_updated & 0b1101000000000:  # a new barometer sample
            if self.ground_alt is None:
                self.ground_alt = s.pressure_alt
            err = (s.pressure_alt - self.ground_alt) - self.z
            self.z += 0.1 * err
            self.vz += 0.05 * err


def mix(thrust: float, roll: float, pitch: float, yaw: float) -> list[float]:
    """Motor outputs in PX4's quad-X order for a collective thrust fraction and torques (fractions of a
    motor's range): roll right = left motors up, pitch up = front motors up, yaw right = the
    counter-clockwise motors (1, 2) up."""
    t = [
        thrust - roll + pitch + yaw,  # 1 front right, counter-clockwise
        thrust + roll - pitch + yaw,  # 2 rear left, counter-clockwise
        thrust + roll + pitch - yaw,  # 3 front left, clockwise
        thrust - roll - pitch - yaw,  # 4 rear right, clockwise
    ]
    return [math.sqrt(min(1.0, max(0.0, x))) for x in t]


def fly(host: str = "127.0.0.1", port: int = 4560, seconds: float = 20.0, gains: HoverGains | None = None) -> float:
    """Hover for `seconds` of simulation time; returns the estimated height at the end (m)."""
    conn = SimulatorConnection(host, port)
    ctl = HoverController(gains)
    conn.hello()
    start_us = None
    try:
        while True:
            s = conn.next_sensor()
            if s is None:
                break
            start_us = s.time_usec if start_us is None else start_us
            conn.actuators(s.time_usec, ctl.step(s))
            if (s.time_usec - start_us) * 1e-6 >= seconds:
                break
    finally:
        conn.close()
    return ctl.z


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=4560)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulation seconds to hover")
    args = ap.parse_args(argv)
    z = fly(args.host, args.port, args.seconds)
    print(f"hovered {args.seconds:g} s; estimated height {z:.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
