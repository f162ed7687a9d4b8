"""The paper's Table 1 controller: three nested PIDs on the twelve outputs, flying a 5 m square at 2 m.

    mavfleet sitl --hil table1 &               # instance 0 listens on TCP 4560
    python -m mavfleet.tools.examples.table1_square [--port 4560]

Benini et al. (2012), section 3.2: position PID -> velocity PID -> attitude PD, each loop's output the
next one's reference. The simulator sends Table 1's outputs (DEBUG_FLOAT_ARRAY "table1": x, y, z, vx,
vy, vz, pitch, roll, yaw, and the angular speeds about pitch, roll, yaw; SI, NED from the vehicle's home,
body rates) and takes its inputs back (DEBUG_FLOAT_ARRAY "table1in": rpm for altitude, pitch, roll and
yaw), in lockstep. The gains are for quad_x (1.4 kg; a rotor lifts a quarter of it at 5600 rpm).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.tools.examples.connection import SimulatorConnection

SQUARE_M = ((0.0, 0.0), (5.0, 0.0), (5.0, 5.0), (0.0, 5.0), (0.0, 0.0))  # north, east (m)


@dataclass
class Table1Gains:
    hover_rpm: float = 5600.0  # rpm at which the rotors hold the weight
    kp_pos: float = 0.8  # (m/s)/m
    max_speed: float = 1.5  # m/s
    kp_vel: float = 2.0  # (m/s^2)/(m/s)
    ki_vel: float = 0.3  # (m/s^2)/m
    max_tilt: float = 0.35  # rad
    kp_att: float = 730.0  # rpm/rad: 30 rad/s^2 per rad on Iyy 0.019 kg m^2
    kd_att: float = 195.0  # rpm/(rad/s)
    kp_yaw: float = 1300.0  # rpm/rad
    kd_yaw: float = 980.0  # rpm/(rad/s)


class Table1Controller:
    """`step(outputs, dt)`: Table 1's four inputs (rpm) from its twelve outputs, toward `target` (N, E, D m)."""

    def __init__(self, gains: Table1Gains | None = None) -> None:
        self.g = gains or Table1Gains()
        self.target = (0.0, 0.0, -2.0)
        self.integral = [0.0, 0.0, 0.0]

    def step(self, y: list[float], dt: float) -> list[float]:
        g = self.g
        pos, vel = y[0:3], y[3:6]
        pitch, roll, yaw, q, p, r = y[6:12]
        # position -> velocity reference, limited
        v_ref = [g.kp_pos * (t - x) for t, x in zip(self.target, pos, strict=True)]
        h = math.hypot(v_ref[0], v_ref[1])
        if h > g.max_speed:
            v_ref[0], v_ref[1] = v_ref[0] * g.max_speed / h, v_ref[1] * g.max_speed / h
        v_ref[2] = max(-1.0, min(1.0, v_ref[2]))
        # velocity -> acceleration reference (NED)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            err = v_ref[i] - vel[i]
            self.integral[i] = max(-2.0, min(2.0, self.integral[i] + err * dt))
            acc[i] = g.kp_vel * err + g.ki_vel * self.integral[i]
        # acceleration -> attitude reference (small angles, in the heading frame)
        c, s = math.cos(yaw), math.sin(yaw)
        a_fwd, a_right = c * acc[0] + s * acc[1], -s * acc[0] + c * acc[1]
        pitch_ref = max(-g.max_tilt, min(g.max_tilt, -a_fwd / GRAVITY))  # nose down to go forward
        roll_ref = max(-g.max_tilt, min(g.max_tilt, a_right / GRAVITY))
        # attitude PD and the collective: Table 1's four inputs
        up = (GRAVITY - acc[2]) / (math.cos(roll) * math.cos(pitch))
        altitude = g.hover_rpm * math.sqrt(max(0.0, up / GRAVITY))
        return [
            altitude,
            g.kp_att * (pitch_ref - pitch) - g.kd_att * q,
            g.kp_att * (roll_ref - roll) - g.kd_att * p,
            g.kp_yaw * _wrap(0.0 - yaw) - g.kd_yaw * r,
        ]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def fly(host: str = "127.0.0.1", port: int = 4560, hold_s: float = 6.0, altitude_m: float = 2.0) -> list[float]:
    """Climb to altitude_m, then fly the square, holding each corner hold_s; returns the distance (m)
    at which each corner was left."""
    conn = SimulatorConnection(host, port)
    ctl = Table1Controller()
    conn.hello()
    misses: list[float] = []
    last_us = None
    corner, held = 0, 0.0
    try:
        while corner < len(SQUARE_M):
            m = conn.next_message("DEBUG_FLOAT_ARRAY")
            if m is None:
                break
            dt = 0.004 if last_us is None else (m.time_usec - last_us) * 1e-6
            last_us = m.time_usec
            y = list(m.data[:12])
            n, e = SQUARE_M[corner]
            ctl.target = (n, e, -altitude_m)
            held += dt
            if held >= hold_s + (4.0 if corner == 0 else 0.0):  # the first corner after the climb
                misses.append(math.dist((n, e, -altitude_m), y[0:3]))
                corner, held = corner + 1, 0.0
            conn.table1(m.time_usec, ctl.step(y, dt))
    finally:
        conn.close()
    return misses


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=4560)
    args = ap.parse_args(argv)
    misses = fly(args.host, args.port)
    print("corner errors when left (m): " + ", ".join(f"{x:.2f}" for x in misses))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
