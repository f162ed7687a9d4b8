"""The smooth takeoff: spool-up after arming, then a ramp of the climb-speed limit, as PX4's TakeoffHandling
(src/modules/mc_pos_control/Takeoff/Takeoff.cpp) and its use in MulticopterPositionControl.cpp.

After arming the rotors idle for COM_SPOOLUP_TIME. Once a setpoint asks the vehicle up (`wants_takeoff`), the
upward velocity limit ramps over MPC_TKO_RAMP_T from -g / MPC_Z_VEL_P_ACC, a velocity setpoint whose velocity
error cancels gravity (no thrust), to the climb speed: the thrust rises from zero and the vehicle lifts off
partway through the ramp. Before the ramp the position loop gives no thrust (the rotors idle) and its
integrators stay reset; until the ramp ends the thrust may go down to zero and the tilt is limited to
MPC_TILTMAX_LND. A landing in flight goes back to READY_FOR_TAKEOFF (no second spool-up), a disarm to DISARMED.
"""

from __future__ import annotations

import math
from enum import IntEnum

from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import TrajectorySetpoint

TAKEOFF_MIN_ALTITUDE_M = 0.2  # a position setpoint this far above the vehicle asks for a takeoff (FlightTask.cpp)
TAKEOFF_MIN_CLIMB_M_S = 0.3  # so does a climb setpoint faster than this (FlightTask::_checkTakeoff)


class TakeoffState(IntEnum):
    """PX4's takeoff_status.takeoff_state, in its order (the states compare)."""

    DISARMED = 0
    SPOOLUP = 1
    READY_FOR_TAKEOFF = 2
    RAMPUP = 3
    FLIGHT = 4


def wants_takeoff(sp: TrajectorySetpoint, position_down_m: float, offboard: bool) -> bool:
    """The setpoint asks the vehicle up: in offboard a position above it, or any climb or upward acceleration
    (MulticopterPositionControl.cpp); from a flight task a position more than TAKEOFF_MIN_ALTITUDE_M above it or a
    climb faster than TAKEOFF_MIN_CLIMB_M_S (FlightTask::_checkTakeoff). NED: up is negative."""
    z, vz, az = sp.position_ned_m[2], sp.velocity_ned_m_s[2], sp.acceleration_ned_m_s2[2]
    if offboard:
        return (math.isfinite(z) and z < position_down_m) or (math.isfinite(vz) and vz < 0) or az < 0
    return (math.isfinite(z) and z < position_down_m - TAKEOFF_MIN_ALTITUDE_M) or vz < -TAKEOFF_MIN_CLIMB_M_S


class TakeoffHandling:
    """The takeoff state and the climb-speed ramp of one vehicle; times in s of the autopilot's clock."""

    def __init__(self, params: ParameterStore) -> None:
        self.state = TakeoffState.DISARMED
        self._armed_at_s = math.nan
        self._progress = 0.0  # of the ramp, 0..1
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        self.spoolup_s = p["COM_SPOOLUP_TIME"]
        self.ramp_s = p["MPC_TKO_RAMP_T"]
        self.ramp_start_up_m_s = -GRAVITY / max(p["MPC_Z_VEL_P_ACC"], 0.01)  # generateInitialRampValue

    def update_state(self, armed: bool, landed: bool, want_takeoff: bool, skip: bool, t_s: float) -> TakeoffState:
        """One step of TakeoffHandling::updateTakeoffState; skip: the position loop does not run (attitude,
        rate or rotor setpoints), so there is nothing to ramp."""
        if not armed:
            self._armed_at_s = math.nan
            self.state = TakeoffState.DISARMED
            return self.state
        if math.isnan(self._armed_at_s):
            self._armed_at_s = t_s
        spooled = t_s - self._armed_at_s >= self.spoolup_s
        s = self.state
        if s is TakeoffState.DISARMED:
            s = TakeoffState.SPOOLUP
        if s is TakeoffState.SPOOLUP and spooled:
            s = TakeoffState.READY_FOR_TAKEOFF
        if s is TakeoffState.READY_FOR_TAKEOFF and want_takeoff:
            s = TakeoffState.RAMPUP
            self._progress = 0.0
        if s is TakeoffState.RAMPUP and self._progress >= 1.0:
            s = TakeoffState.FLIGHT
        if s is TakeoffState.FLIGHT and landed:
            s = TakeoffState.READY_FOR_TAKEOFF
        self.state = TakeoffState.FLIGHT if skip else s
        return self.state

    def update_ramp(self, dt: float, climb_m_s: float) -> float:
        """The upward velocity limit (m/s, up positive; negative: the setpoint is kept going down) for the climb
        speed climb_m_s the setpoint allows: TakeoffHandling::updateRamp."""
        if self.state < TakeoffState.RAMPUP:
            return self.ramp_start_up_m_s
        if self.state is TakeoffState.RAMPUP:
            self._progress = self._progress + dt / self.ramp_s if self.ramp_s > dt else 1.0
            if self._progress < 1.0:
                return self.ramp_start_up_m_s + self._progress * (climb_m_s - self.ramp_start_up_m_s)
        return climb_m_s

    @property
    def taken_off(self) -> bool:
        """The ramp has started: the position loop runs (before it, no thrust)."""
        return self.state >= TakeoffState.RAMPUP

    @property
    def flying(self) -> bool:
        return self.state is TakeoffState.FLIGHT
