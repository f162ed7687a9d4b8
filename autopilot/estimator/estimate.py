"""What the estimator hands the controllers."""

from __future__ import annotations

from dataclasses import dataclass, field

from mavfleet.autopilot.mathutil import Quat, Vec3, euler_from_quat


@dataclass(slots=True)  # built every tick: not frozen, which is slower to construct
class Estimate:
    """Vehicle state in the autopilot's local NED frame (origin: see LocalFrame)."""

    time_us: int
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3
    quaternion: Quat  # [w, x, y, z], body FRD to NED
    rates_frd_rad_s: Vec3  # bias-corrected
    attitude_valid: bool
    position_valid: bool
    _euler: Vec3 | None = field(default=None, repr=False, compare=False)  # euler()'s, once computed

    def euler(self) -> Vec3:
        """Roll, pitch, yaw (rad, ZYX) of the quaternion, computed once for all who read them (the failure
        detector every tick, the telemetry at its rates)."""
        if self._euler is None:
            self._euler = euler_from_quat(self.quaternion)
        return self._euler
