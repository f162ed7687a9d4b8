"""Setpoints at each level of the control cascade, PX4 style: NaN means "not set"."""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavfleet.autopilot.mathutil import NAN, Quat, Vec3

NAN3: Vec3 = (NAN, NAN, NAN)
_INFINITIES = frozenset((math.inf, -math.inf))


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """Position/velocity/acceleration target in local NED, as PX4's trajectory_setpoint.

    Each axis of position, velocity and acceleration may be NaN to leave it free: position
    with velocity means "track this point moving at this velocity"; an axis with neither
    position nor velocity holds zero velocity.
    yaw (rad) NaN holds the current heading unless yawspeed (rad/s) is given.
    """

    position_ned_m: Vec3 = NAN3
    velocity_ned_m_s: Vec3 = NAN3
    acceleration_ned_m_s2: Vec3 = NAN3
    yaw_rad: float = NAN
    yawspeed_rad_s: float = NAN

    def __post_init__(self) -> None:
        p, v, a = self.position_ned_m, self.velocity_ned_m_s, self.acceleration_ned_m_s2
        # the common case in one pass (a setpoint is built every outer-loop tick); sum() refuses what is not a
        # number, as math.isinf does; the loops below name what is wrong
        if len(p) == len(v) == len(a) == 3:
            values = (*p, *v, *a, self.yaw_rad, self.yawspeed_rad_s)
            sum(values)
            if _INFINITIES.isdisjoint(values):
                return
        for name in ("position_ned_m", "velocity_ned_m_s", "acceleration_ned_m_s2"):
            v = getattr(self, name)
            if len(v) != 3 or any(math.isinf(c) for c in v):
                raise ValueError(f"{name} must be 3 components, each finite or NaN, got {v!r}")
        for name in ("yaw_rad", "yawspeed_rad_s"):
            if math.isinf(getattr(self, name)):
                raise ValueError(f"{name} must be finite or NaN, got {getattr(self, name)!r}")

    @classmethod
    def hold(cls, position_ned_m: Vec3, yaw_rad: float = NAN) -> TrajectorySetpoint:
        return cls(position_ned_m, (0.0, 0.0, 0.0), NAN3, yaw_rad)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Attitude (quaternion [w, x, y, z], body to NED) and collective thrust (0..1 of maximum)."""

    quaternion: Quat
    thrust: float
    yawspeed_ff_rad_s: float = 0.0


@dataclass(frozen=True, slots=True)
class RateSetpoint:
    """Body FRD rates (rad/s) and collective thrust (0..1 of maximum)."""

    rates_frd_rad_s: Vec3
    thrust: float


@dataclass(frozen=True, slots=True)
class RotorSetpoint:
    """Direct normalised rotor commands (0..1), bypassing the whole cascade."""

    commands: tuple[float, ...]
