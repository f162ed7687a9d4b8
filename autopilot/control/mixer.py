"""Control allocation: normalised collective thrust and torque to four motor outputs.

As PX4's control allocator: the effectiveness matrix comes from the autopilot's own parameters
(CA_ROTOR{i}_PX/PY/KM/CT), never from the simulator, and its pseudo-inverse is normalised as
src/modules/control_allocator/ControlAllocation/ControlAllocationPseudoInverse.cpp does it:
a unit roll or pitch torque moves the motors by +-1/sqrt(2) on a symmetric quad X, a unit yaw
torque by +-1, a unit thrust all of them by 1. Saturation keeps roll and pitch first: their
share is scaled down until it fits, thrust is lowered to make room at the top but never raised to
make room at the bottom (there roll and pitch are cut), and yaw gets what headroom remains: PX4's
allocation without airmode (MC_AIRMODE 0, ControlAllocationSequentialDesaturation::mixAirmodeDisabled,
"never allow to increase the thrust to unsaturate a motor"). The per-motor normalised thrust becomes a motor
output through the thrust curve THR_MDL_FAC (PX4's FunctionMotors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import sqrt

import numpy as np

from mavfleet.autopilot.jit import jit_inline, jittable
from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.params import ParameterStore


@dataclass(frozen=True, slots=True)
class Rotor:
    """One rotor as the autopilot knows it: body FRD position (m), thrust at full output (N) and
    torque per thrust (m, positive for a rotor turning counter-clockwise seen from above)."""

    x_m: float
    y_m: float
    ct_n: float
    km_m: float


def rotors_from_params(p: ParameterStore) -> tuple[Rotor, ...]:
    """The rotors of CA_ROTOR_COUNT and CA_ROTOR{i}_*."""
    return tuple(
        Rotor(p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_CT"], p[f"CA_ROTOR{i}_KM"])
        for i in range(int(p["CA_ROTOR_COUNT"]))
    )


def normalised_allocation(rotors: tuple[Rotor, ...]) -> np.ndarray:
    """Columns (roll, pitch, yaw, thrust) of PX4's normalised pseudo-inverse, one row per rotor."""
    if len(rotors) != 4:
        raise ValueError(f"the mixer flies quadrotors: 4 rotors, got {len(rotors)}")
    effectiveness = np.array(
        [
            [-r.y_m * r.ct_n for r in rotors],
            [r.x_m * r.ct_n for r in rotors],
            [r.km_m * r.ct_n for r in rotors],
            [r.ct_n for r in rotors],
        ]
    )
    if np.linalg.matrix_rank(effectiveness) < 4:
        raise ValueError("rotor geometry (CA_ROTOR*) cannot produce independent roll, pitch, yaw and thrust")
    mix = np.linalg.pinv(effectiveness)
    n_roll = max(1, int(np.sum(np.abs(mix[:, 0]) > 1e-3)))
    n_pitch = max(1, int(np.sum(np.abs(mix[:, 1]) > 1e-3)))
    rp_scale = max(
        sqrt(float(mix[:, 0] @ mix[:, 0]) / (n_roll / 2)), sqrt(float(mix[:, 1] @ mix[:, 1]) / (n_pitch / 2))
    )
    thrust = np.abs(mix[:, 3])
    scale = np.array([rp_scale, rp_scale, float(mix[:, 2].max()), float(thrust[thrust > 1e-9].mean())])
    mix = mix / scale
    mix[np.abs(mix) < 1e-3] = 0.0
    return mix


class Mixer:
    def __init__(self, params: ParameterStore) -> None:
        self.apply_params(params)
        self.saturated = (False, False, False)  # roll, pitch, yaw torque cut by the last mix (for anti-windup)
        self.yaw_cut = False

    def apply_params(self, p: ParameterStore) -> None:
        self._mix = np.ascontiguousarray(normalised_allocation(rotors_from_params(p)))
        self._thrust_model = float(p["THR_MDL_FAC"])
        self.rotor_count = self._mix.shape[0]

    def mix(self, thrust: float, torque: Vec3) -> list[float]:
        """Motor outputs (0..1) for a collective thrust (0..1) and a body torque (normalised, FRD)."""
        c0, c1, c2, c3, rp_cut, yaw_cut = allocate(self._mix, self._thrust_model, thrust, torque)
        # yaw, the axis allocation serves last, is cut in every sharp turn; stopping its integrator then slows
        # a yaw step's settling, so only roll and pitch are flagged
        self.saturated = (rp_cut, rp_cut, False)
        self.yaw_cut = yaw_cut
        return [c0, c1, c2, c3]


@jit_inline
def allocate(mix, thrust_model: float, thrust: float, torque: Vec3):
    """Four motor outputs (0..1), then whether roll/pitch and yaw were cut, for a collective thrust (0..1)
    and a normalised torque (FRD); mix: normalised_allocation's columns (roll, pitch, yaw, thrust).

    Written out for four rotors: this runs every control tick.
    """
    tx, ty, tz = torque
    a0 = mix[0, 0] * tx + mix[0, 1] * ty
    a1 = mix[1, 0] * tx + mix[1, 1] * ty
    a2 = mix[2, 0] * tx + mix[2, 1] * ty
    a3 = mix[3, 0] * tx + mix[3, 1] * ty
    span = max(a0, a1, a2, a3) - min(a0, a1, a2, a3)
    rp_cut = span > 1.0
    if rp_cut:  # roll/pitch alone exceed the range: scale them down
        a0, a1, a2, a3 = a0 / span, a1 / span, a2 / span, a3 / span
    t0, t1, t2, t3 = mix[0, 3] * thrust, mix[1, 3] * thrust, mix[2, 3] * thrust, mix[3, 3] * thrust
    high = max(t0 + a0, t1 + a1, t2 + a2, t3 + a3) - 1.0
    if high > 0.0:  # thrust gives way to attitude at the top
        t0, t1, t2, t3 = t0 - high, t1 - high, t2 - high, t3 - high
    # never more thrust to make room at the bottom: roll and pitch are cut there (at no thrust, to nothing)
    g = min(_room(t0, a0), _room(t1, a1), _room(t2, a2), _room(t3, a3))
    rp_cut = rp_cut or g < 1.0
    f0, f1, f2, f3 = t0 + g * a0, t1 + g * a1, t2 + g * a2, t3 + g * a3
    y0, y1, y2, y3 = mix[0, 2] * tz, mix[1, 2] * tz, mix[2, 2] * tz, mix[3, 2] * tz
    k = min(_yaw_room(f0, y0), _yaw_room(f1, y1), _yaw_room(f2, y2), _yaw_room(f3, y3))
    f = thrust_model
    return (
        _output(f0 + k * y0, f),
        _output(f1 + k * y1, f),
        _output(f2 + k * y2, f),
        _output(f3 + k * y3, f),
        rp_cut,
        k < 1.0,
    )


@jittable
def _room(t: float, a: float) -> float:
    """Fraction (0..1) of the roll/pitch share a that keeps a motor's normalised thrust t + a at least 0."""
    if a < 0.0 and t + a < 0.0:
        return max(0.0, t / -a) if t > 0.0 else 0.0
    return 1.0


@jittable
def _yaw_room(f: float, y: float) -> float:
    """Fraction (0..1) of the yaw share y that fits in a motor's normalised thrust f within [0, 1]."""
    if y > 0.0 and f + y > 1.0:
        return max(0.0, (1.0 - f) / y)
    if y < 0.0 and f + y < 0.0:
        return max(0.0, -f / y)
    return 1.0


@jittable
def _output(t: float, factor: float) -> float:
    """Motor output for a normalised thrust t: the inverse of thrust = (1-f) u + f u^2 (PX4's THR_MDL_FAC)."""
    if t <= 0.0:
        return 0.0
    if t >= 1.0:
        return 1.0
    if factor <= 0.0:
        return t
    b = 1.0 - factor
    return (-b + math.sqrt(b * b + 4.0 * factor * t)) / (2.0 * factor)
