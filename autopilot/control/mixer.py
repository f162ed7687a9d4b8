"""Control allocation: collective thrust and body torques to four rotor commands.

The geometry comes from the airframe (rotor positions, thrust at full command, torque per
thrust and spin), so no gain is tuned for one frame. Saturation keeps roll and pitch first:
their torque is scaled down until it fits, thrust is shifted to make room, and yaw gets what
headroom remains (PX4's allocation without airmode).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import sqrt

import numpy as np

from mavfleet.autopilot.mathutil import Vec3


@dataclass(frozen=True, slots=True)
class RotorGeometry:
    """One rotor as the autopilot knows it (body FRD)."""

    x_m: float
    y_m: float
    max_thrust_n: float  # thrust at command 1; thrust ~ command^2
    torque_per_thrust_m: float  # reaction torque / thrust
    spin: int  # +1 clockwise seen from above


@dataclass(frozen=True, slots=True)
class MultirotorGeometry:
    mass_kg: float
    inertia_kg_m2: Vec3
    rotors: tuple[RotorGeometry, ...]

    @property
    def max_thrust_n(self) -> float:
        return sum(r.max_thrust_n for r in self.rotors)

    @property
    def hover_thrust(self) -> float:
        """Collective thrust (fraction of maximum) that holds the weight."""
        return self.mass_kg * 9.80665 / self.max_thrust_n


class Mixer:
    def __init__(self, geometry: MultirotorGeometry) -> None:
        self.geometry = geometry
        rows = [
            [1.0 for _ in geometry.rotors],
            [-r.y_m for r in geometry.rotors],
            [r.x_m for r in geometry.rotors],
            [-r.spin * r.torque_per_thrust_m for r in geometry.rotors],
        ]
        if len(geometry.rotors) != 4:
            raise ValueError(f"the mixer flies quadrotors: 4 rotors, got {len(geometry.rotors)}")
        effectiveness = np.array(rows)
        if np.linalg.matrix_rank(effectiveness) < 4:
            raise ValueError("rotor geometry cannot produce independent thrust, roll, pitch and yaw")
        inv = np.linalg.pinv(effectiveness)
        self._thrust_col = inv[:, 0].tolist()
        self._roll_col = inv[:, 1].tolist()
        self._pitch_col = inv[:, 2].tolist()
        self._yaw_col = inv[:, 3].tolist()
        self._fmax = [r.max_thrust_n for r in geometry.rotors]
        self._fmin = min(self._fmax)
        self.saturated = (False, False, False)  # roll, pitch, yaw torque cut by the last mix (for anti-windup)
        self.yaw_cut = False

    def mix(self, thrust_n: float, torque_nm: Vec3) -> list[float]:
        """Rotor commands (0..1) for collective thrust (N) and body torque (N m, FRD).

        Written out for four rotors: this runs every control tick.
        """
        tx, ty, tz = torque_nm
        (r0, r1, r2, r3), (p0, p1, p2, p3) = self._roll_col, self._pitch_col
        a0, a1, a2, a3 = r0 * tx + p0 * ty, r1 * tx + p1 * ty, r2 * tx + p2 * ty, r3 * tx + p3 * ty
        span = max(a0, a1, a2, a3) - min(a0, a1, a2, a3)
        rp_cut = span > self._fmin
        if rp_cut:  # roll/pitch alone exceed the range: scale them down
            k = self._fmin / span
            a0, a1, a2, a3 = a0 * k, a1 * k, a2 * k, a3 * k
        t0, t1, t2, t3 = self._thrust_col
        f0, f1, f2, f3 = t0 * thrust_n + a0, t1 * thrust_n + a1, t2 * thrust_n + a2, t3 * thrust_n + a3
        m0, m1, m2, m3 = self._fmax
        low = min(f0, f1, f2, f3)
        high = max(f0 - m0, f1 - m1, f2 - m2, f3 - m3)
        shift = -low if low < 0.0 else -high if high > 0.0 else 0.0  # thrust gives way to attitude
        f0, f1, f2, f3 = f0 + shift, f1 + shift, f2 + shift, f3 + shift
        y0, y1, y2, y3 = (c * tz for c in self._yaw_col)
        k = min(_yaw_room(f0, y0, m0), _yaw_room(f1, y1, m1), _yaw_room(f2, y2, m2), _yaw_room(f3, y3, m3))
        # yaw, the axis allocation serves last, is cut in every sharp turn; stopping its integrator then
        # made the 90 deg yaw step settle 40 % slower (1.64 -> 2.32 s, quad_x), so only roll and pitch are flagged
        self.saturated = (rp_cut, rp_cut, False)
        self.yaw_cut = k < 1.0
        return [
            _command(f0 + k * y0, m0),
            _command(f1 + k * y1, m1),
            _command(f2 + k * y2, m2),
            _command(f3 + k * y3, m3),
        ]


def _yaw_room(f: float, y: float, fmax: float) -> float:
    """Fraction (0..1) of the yaw share y that fits in rotor thrust f within [0, fmax]."""
    if y > 0.0 and f + y > fmax:
        return max(0.0, (fmax - f) / y)
    if y < 0.0 and f + y < 0.0:
        return max(0.0, -f / y)
    return 1.0


def _command(f: float, fmax: float) -> float:
    """Normalised command for a thrust (thrust grows with command squared)."""
    return 0.0 if f <= 0.0 else 1.0 if f >= fmax else sqrt(f / fmax)
