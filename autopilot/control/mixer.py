"""Control allocation: collective thrust and body torques to four rotor commands.

The geometry comes from the airframe (rotor positions, thrust at full command, torque per
thrust and spin), so no gain is tuned for one frame. Saturation keeps roll and pitch first:
their torque is scaled down until it fits, thrust is shifted to make room, and yaw gets what
headroom remains (PX4's allocation without airmode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
        self._n = len(geometry.rotors)
        self.status = MixerStatus()

    def mix(self, thrust_n: float, torque_nm: Vec3) -> list[float]:
        """Rotor commands (0..1) for collective thrust (N) and body torque (N m, FRD)."""
        n, fmax = self._n, self._fmax
        tc, rc, pc, yc = self._thrust_col, self._roll_col, self._pitch_col, self._yaw_col
        tx, ty, tz = torque_nm
        st = self.status
        st.saturated_roll_pitch = st.saturated_yaw = st.saturated_thrust = False
        rp = [rc[i] * tx + pc[i] * ty for i in range(n)]
        span = max(rp) - min(rp)
        fmin_all = min(fmax)
        if span > fmin_all:  # roll/pitch alone exceed the range: scale them down
            k = fmin_all / span
            rp = [v * k for v in rp]
            st.saturated_roll_pitch = True
        f = [tc[i] * thrust_n + rp[i] for i in range(n)]
        low = min(f[i] for i in range(n))
        high = max(f[i] - fmax[i] for i in range(n))
        if low < 0.0:  # raise thrust to keep attitude authority
            f = [v - low for v in f]
            st.saturated_thrust = True
        elif high > 0.0:
            f = [f[i] - high for i in range(n)]
            st.saturated_thrust = True
        yaw = [yc[i] * tz for i in range(n)]
        k = 1.0
        for i in range(n):
            y = yaw[i]
            if y > 0.0 and f[i] + y > fmax[i]:
                k = min(k, max(0.0, (fmax[i] - f[i]) / y))
            elif y < 0.0 and f[i] + y < 0.0:
                k = min(k, max(0.0, -f[i] / y))
        if k < 1.0:
            st.saturated_yaw = True
        out = []
        for i in range(n):
            fi = f[i] + k * yaw[i]
            fi = 0.0 if fi < 0.0 else fmax[i] if fi > fmax[i] else fi
            out.append(math.sqrt(fi / fmax[i]))
        return out
