"""Land detection: no vertical motion while the controller asks for little thrust.

A landed vehicle leaves the ground state once the controller asks for more than the minimal thrust, as PX4's
MulticopterLandDetector::_get_maybe_landed_state (src/modules/land_detector/MulticopterLandDetector.cpp):
MPC_THR_MIN plus a tenth of the range up to the hover thrust (the takeoff ramp crosses it early, before the
vehicle lifts off), or once it has climbed TAKEOFF_CLIMB_M.

`on_ground` stays true from a landing until the vehicle has climbed TAKEOFF_CLIMB_M: the rate controller's
integrators and the hover thrust estimator wait for it. PX4's wait only for the minimal thrust (mc_rate_control
and mc_hover_thrust_estimator: maybe_landed or landed); here, in the second of the takeoff ramp before lift-off,
the legs' ground contact holds the vehicle at the small tilt it rests at, the rate integrators wound up against it
and kicked the vehicle 0.13 m sideways at lift-off (0.05 m when they wait), and the hover thrust estimator learnt
the ramp's low thrust as the hover thrust (0.13-0.2 m of height lost in the hover after)."""

from __future__ import annotations

from mavfleet.autopilot.estimator import Estimate

GROUND_CONTACT_S = 0.4
MAX_CLIMB_RATE_M_S = 0.25
LOW_THRUST_OF_HOVER = 0.75
TAKEOFF_CLIMB_M = 0.3
MINIMAL_THRUST_OF_RANGE = 0.1  # of the range from MPC_THR_MIN to the hover thrust: above it, not landed


class LandDetector:
    """Tracks whether the vehicle is on the ground (starts landed)."""

    def __init__(self, hover_thrust: float, min_thrust: float) -> None:
        """hover_thrust, min_thrust: the hover thrust and MPC_THR_MIN (normalised collective thrust)."""
        self.hover_thrust = hover_thrust
        self.min_thrust = min_thrust
        self.landed = True
        self.on_ground = True
        self._contact_s = 0.0
        self._ground_z: float | None = None

    def update(self, est: Estimate, thrust: float, armed: bool, descending: bool, dt: float) -> bool:
        z, vz = est.position_ned_m[2], est.velocity_ned_m_s[2]
        if not armed:
            self.landed = self.on_ground = True
            self._ground_z = z
            return True
        if self._ground_z is None:
            self._ground_z = z
        climbed = self._ground_z - z > TAKEOFF_CLIMB_M
        if self.on_ground and climbed:
            self.on_ground = False
        if self.landed:
            minimal = self.min_thrust + (self.hover_thrust - self.min_thrust) * MINIMAL_THRUST_OF_RANGE
            if thrust > minimal or climbed:
                self.landed = False
                self._contact_s = 0.0
            return self.landed
        if descending and abs(vz) < MAX_CLIMB_RATE_M_S and thrust < LOW_THRUST_OF_HOVER * self.hover_thrust:
            self._contact_s += dt
        else:
            self._contact_s = 0.0
        if self._contact_s >= GROUND_CONTACT_S:
            self.landed = self.on_ground = True
            self._ground_z = z
        return self.landed
