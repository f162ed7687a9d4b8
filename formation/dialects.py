"""What the daemon says to a vehicle, by the autopilot it runs: a class per dialect, chosen by HEARTBEAT's autopilot.

The daemon's flight is the same for every autopilot (connect, the mode it commands in, arm, [take off,] ready, fly,
land); a dialect says how each step is asked and seen. A third autopilot is one more class here and a line in
DIALECTS.

- PX4 (`Px4Dialect`): OFFBOARD, which PX4 enters only while setpoints stream (so they stream first); armed on the
  ground in OFFBOARD, the mission's first setpoints lift it; velocity in x, y with the altitude as a position in z;
  NAV_LAND at the end. PX4's offboard-loss failsafe (COM_OF_LOSS_T, then COM_OBL_RC_ACT) takes it out of OFFBOARD
  when the setpoints stop; the daemon asks for OFFBOARD again when the vehicle says that was why.
- ArduPilot Copter (`ArduCopterDialect`): GUIDED, set once the vehicle has a position (ArduCopter's boot resets a
  mode set earlier to STABILIZE, so the mode is confirmed in HEARTBEAT and asked again until it holds), armed in
  GUIDED, MAV_CMD_NAV_TAKEOFF to the mission's starting height (ArduCopter does not climb on a position target from
  the ground, and disarms after DISARM_DELAY if it does not take off), velocity-only SET_POSITION_TARGET_LOCAL_NED
  (ArduCopter reads any position bit set as "position ignored", ArduCopter/GCS_MAVLink_Copter.cpp
  handle_message_set_position_target_local_ned, so the altitude is held by the daemon: a vertical velocity toward
  it), streamed (a velocity target stops after GUID_TIMEOUT, 3 s), and LAND mode at the end. ArduCopter's mode
  numbers are ArduCopter/mode.h's.
"""

from __future__ import annotations

import math
from enum import IntEnum

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.formation.law import AttitudeCommand
from mavfleet.formation.vehicle_client import VehicleClient
from mavfleet.logs.rotations import quat_from_euler

M = mavlink


# PX4's main mode OFFBOARD (src/modules/commander/px4_custom_mode.h), HEARTBEAT custom_mode bits 16-23: the
# daemon's own, as it flies any PX4 and depends on no autopilot of ours (tests/test_layout.py)
PX4_MAIN_OFFBOARD = 6


class CopterMode(IntEnum):
    """ArduCopter's flight mode numbers, HEARTBEAT's custom_mode (ArduCopter/mode.h, Mode::Number)."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17


ALTITUDE_GAIN_1_S = 1.0  # ArduPilot: the vertical velocity toward the commanded altitude, per metre off it
MAX_CLIMB_M_S = 2.5  # and at most this (ArduCopter's WPNAV_SPEED_UP default)


class Px4Dialect:
    name = "PX4"
    mode_name = "OFFBOARD"
    setpoints_before_mode = True  # PX4 refuses OFFBOARD without a setpoint stream
    takes_off = False  # armed on the ground, the mission's setpoints lift it
    flies_attitude = True  # a law's AttitudeCommand, as OFFBOARD SET_ATTITUDE_TARGET (fly_attitude)
    mode_may_reset = False
    land_command = M.MAV_CMD_NAV_LAND  # what land() sends, whose ACK says a refusal

    def in_mode(self, c: VehicleClient) -> bool:
        return (c.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD

    def set_mode(self, c: VehicleClient) -> None:
        c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD)

    def wants_request(self, c: VehicleClient) -> bool:
        """Something the daemon connects on is missing that the vehicle sends only when asked."""
        return c.origin is None

    def request_while_connecting(self, c: VehicleClient) -> None:
        """PX4 streams its position unasked, and sends its origin on change only."""
        c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)

    def takeoff(self, c: VehicleClient, height_m: float) -> None:
        raise NotImplementedError("PX4 takes off on the mission's setpoints")

    def fly(self, c: VehicleClient, vel_ned_m_s, down_m: float, yaw_rad: float) -> None:
        """Horizontal velocity at an altitude (local down, m), PX4's velocity-and-position-z setpoint."""
        c.velocity_altitude(vel_ned_m_s, down_m, yaw_rad)

    def fly_attitude(self, c: VehicleClient, a: AttitudeCommand) -> None:
        """An attitude (or body rates) and thrust: SET_ATTITUDE_TARGET, which PX4 flies in OFFBOARD
        (mavlink_receiver.cpp handle_message_set_attitude_target)."""
        if a.euler_rad is None:
            c.rates_target(a.rates_frd_rad_s, a.thrust)
        else:
            c.attitude_target(quat_from_euler(*a.euler_rad), a.thrust)

    def land(self, c: VehicleClient) -> None:
        c.land()

    def is_landing(self, c: VehicleClient) -> bool:
        """The landing was asked and taken: NAV_LAND acknowledged."""
        ack = c.acks.get(self.land_command)
        return ack is not None and ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)

    def left_for_failsafe(self, c: VehicleClient) -> bool:
        """The vehicle left OFFBOARD for its offboard-loss failsafe (its STATUSTEXT says so), not for a geofence,
        a battery failsafe or a pilot: only that one the daemon undoes."""
        return any("offboard" in t.lower() and "lost" in t.lower() for t in c.texts[-3:])

    def mode_label(self, c: VehicleClient) -> str:
        return f"mode {c.custom_mode:#x}"


class ArduCopterDialect:
    name = "ArduPilot Copter"
    mode_name = "GUIDED"
    setpoints_before_mode = False
    takes_off = True
    # GUIDED reads SET_ATTITUDE_TARGET's thrust as a climb rate unless GUID_OPTIONS has SetAttitudeTarget_ThrustAsThrust
    # (ArduCopter/mode_guided.cpp set_attitude_target_provides_thrust): not flown
    flies_attitude = False
    mode_may_reset = True  # ArduCopter's boot ends in STABILIZE ("ArduPilot Ready"), whatever was set before
    land_command = M.MAV_CMD_DO_SET_MODE  # LAND mode

    def in_mode(self, c: VehicleClient) -> bool:
        return c.custom_mode == CopterMode.GUIDED

    def set_mode(self, c: VehicleClient, mode: CopterMode = CopterMode.GUIDED) -> None:
        c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))

    def wants_request(self, c: VehicleClient) -> bool:
        return c.origin is None or not c.has_position

    def request_while_connecting(self, c: VehicleClient) -> None:
        """ArduPilot streams what its SRn_ rates say (LOCAL_POSITION_NED not on every port): the position is asked for
        before the daemon can connect, by message (4.0 and later) and by stream group (older firmware), with the
        origin."""
        if not c.has_position:
            c.set_message_interval(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0)
            c.request_data_stream(M.MAV_DATA_STREAM_POSITION, 10)
        if c.origin is None:
            c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)

    def takeoff(self, c: VehicleClient, height_m: float) -> None:
        """MAV_CMD_NAV_TAKEOFF to height_m above where it stands (param7, m); ArduCopter refuses it (FAILED) unless
        armed in GUIDED."""
        c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, height_m)

    def fly(self, c: VehicleClient, vel_ned_m_s, down_m: float, yaw_rad: float) -> None:
        """Velocity only, the altitude held by a vertical velocity toward it (ArduCopter takes no position in z with a
        velocity in x, y)."""
        vn, ve, vd = vel_ned_m_s
        error = down_m - c.local.position_ned_m[2]
        climb = max(-MAX_CLIMB_M_S, min(MAX_CLIMB_M_S, vd + ALTITUDE_GAIN_1_S * error))
        c.velocity((vn, ve, climb), yaw_rad)

    def land(self, c: VehicleClient) -> None:
        self.set_mode(c, CopterMode.LAND)

    def is_landing(self, c: VehicleClient) -> bool:
        return c.custom_mode == CopterMode.LAND

    def left_for_failsafe(self, c: VehicleClient) -> bool:
        """ArduCopter's failsafes (battery, GCS, EKF, fence) switch to RTL, LAND or BRAKE for good reasons and its
        GUIDED has no companion-loss failsafe (GUID_TIMEOUT only stops the velocity): nothing the daemon undoes."""
        return False

    def mode_label(self, c: VehicleClient) -> str:
        try:
            return f"mode {CopterMode(c.custom_mode).name}"
        except ValueError:
            return f"mode {c.custom_mode}"


Dialect = Px4Dialect | ArduCopterDialect
DIALECTS: dict[int, type[Px4Dialect] | type[ArduCopterDialect]] = {
    M.MAV_AUTOPILOT_PX4: Px4Dialect,
    M.MAV_AUTOPILOT_ARDUPILOTMEGA: ArduCopterDialect,
}
COPTER_TYPES = frozenset({
    M.MAV_TYPE_QUADROTOR, M.MAV_TYPE_HEXAROTOR, M.MAV_TYPE_OCTOROTOR, M.MAV_TYPE_TRICOPTER,
    M.MAV_TYPE_COAXIAL, M.MAV_TYPE_HELICOPTER, M.MAV_TYPE_DODECAROTOR, M.MAV_TYPE_DECAROTOR,
})  # fmt: skip


def dialect_for(autopilot: int, vehicle_type: int) -> Dialect | str:
    """The dialect of a vehicle whose HEARTBEAT says this autopilot and type, or why there is none."""
    cls = DIALECTS.get(autopilot)
    if cls is None:
        return (f"its autopilot is {_enum_name('MAV_AUTOPILOT', autopilot)}: the daemon speaks PX4's and ArduPilot's "
                "(formation/dialects.py)")  # fmt: skip
    if cls is ArduCopterDialect and vehicle_type not in COPTER_TYPES:
        return f"it is an ArduPilot {_enum_name('MAV_TYPE', vehicle_type)}: the daemon flies ArduPilot's Copter only"
    return cls()


def _enum_name(enum: str, value: int) -> str:
    entry = M.enums.get(enum, {}).get(value)
    return f"{entry.name} ({value})" if entry is not None else str(value)
