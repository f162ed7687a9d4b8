"""Land detection: no vertical motion while the controller asks for little thrust."""

from __future__ import annotations

from mavfleet.autopilot.estimator import Estimate

GROUND_CONTACT_S = 0.4
MAX_CLIMB_RATE_M_S = 0.25
LOW_THRUST_OF_HOVER = 0.75
TAKEOFF_CLIMB_M = 0.3


class LandDetector:
    """Tracks whether the vehicle is on the ground (starts landed)."""

    def __init__(self, hover_thrust: float) -> None:
        self.hover_thrust = hover_thrust
        self.landed = True
        self._contact_s = 0.0
        self._ground_z: float | None = None

    def update(self, est: Estimate, thrust: float, armed: bool, descending: bool, dt: float) -> bool:
        z, vz = est.position_ned_m[2], est.velocity_ned_m_s[2]
        if not armed:
            self.landed = True
            self._ground_z = z
            return True
        if self.landed:
            if self._ground_z is None:
                self._ground_z = z
            if self._ground_z - z > TAKEOFF_CLIMB_M:
                self.landed = False
                self._contact_s = 0.0
            return self.landed
        if descending and abs(vz) < MAX_CLIMB_RATE_M_S and thrust < LOW_THRUST_OF_HOVER * self.hover_thrust:
            self._contact_s += dt
        else:
            self._contact_s = 0.0
        if self._contact_s >= GROUND_CONTACT_S:
            self.landed = True
            self._ground_z = z
        return self.landed
