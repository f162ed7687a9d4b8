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

from autopilot.mathutil import Vec3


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


@dataclass
class MixerStatus:
    saturated_roll_pitch: bool = False
    saturated_yaw: bool = False
    saturated_thrust: bool = False


class Mixer:
    def __init__(self, geometry: MultirotorGeometry) -> None:
        self.geometry = geometry
        rows = [
            [1.0 for _ in geometry.rotors],
            [-r.y_m for r in geometry.rotors],
            [r.x_m for r in geometry.rotors],
            [-r.spin * r.torque_per_thrust_m for r in geometry.rotors],
        ]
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
        self.status = MixerStatus()

    def mix(self, thrust_n: float, torque_nm: Vec3) -> list[float]:
        """Rotor commands (0..1) for collective thrust (N) and body torque (N m, FRD)."""
        fmax = self._fmax
        tx, ty, tz = torque_nm
        st = self.status
        rp = [r * tx + p * ty for r, p in zip(self._roll_col, self._pitch_col)]
        span = max(rp) - min(rp)
        st.saturated_roll_pitch = span > self._fmin
        if st.saturated_roll_pitch:  # roll/pitch alone exceed the range: scale them down
            k = self._fmin / span
            rp = [v * k for v in rp]
        f = [t * thrust_n + v for t, v in zip(self._thrust_col, rp)]
        low = min(f)
        high = max([fi - m for fi, m in zip(f, fmax)])
        st.saturated_thrust = low < 0.0 or high > 0.0
        if low < 0.0:  # raise thrust to keep attitude authority
            f = [v - low for v in f]
        elif high > 0.0:
            f = [v - high for v in f]
        yaw = [y * tz for y in self._yaw_col]
        k = 1.0
        for fi, y, m in zip(f, yaw, fmax):
            if y > 0.0 and fi + y > m:
                k = min(k, max(0.0, (m - fi) / y))
            elif y < 0.0 and fi + y < 0.0:
                k = min(k, max(0.0, -fi / y))
        st.saturated_yaw = k < 1.0
        out = []
        for fi, y, m in zip(f, yaw, fmax):
            fi += k * y
            out.append(0.0 if fi <= 0.0 else 1.0 if fi >= m else sqrt(fi / m))
        return out
