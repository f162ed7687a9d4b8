"""PX4's MAVLink conventions: heartbeat mode flags, custom modes, landed states."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.modes import PX4_MAIN_AUTO, FlightMode

AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
)
STICK_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
# HEARTBEAT base_mode flags by mode, as PX4's get_mavlink_navigation_mode sets them from the control mode
MODE_FLAGS = {
    FlightMode.MANUAL: STICK_FLAGS,
    FlightMode.STABILIZED: STICK_FLAGS,
    FlightMode.ALTCTL: STICK_FLAGS,
    FlightMode.ACRO: mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    FlightMode.POSCTL: STICK_FLAGS | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED,
}


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT base_mode as PX4's commander sets it (get_mavlink_navigation_mode)."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAGS.get(mode, AUTO_FLAGS)
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def mode_from_custom(main_mode: int, sub_mode: int) -> FlightMode | None:
    """The flight mode for a PX4 (main, sub) pair as PX4's DO_SET_MODE reads it (Commander::handle_command): the
    sub mode counts only for AUTO, whose sub mode 0 means MISSION; None for a pair PX4 does not have."""
    if main_mode == PX4_MAIN_AUTO and sub_mode == 0:
        return FlightMode.AUTO_MISSION
    for mode in FlightMode:
        if mode.main_mode == main_mode and (main_mode != PX4_MAIN_AUTO or mode.sub_mode == sub_mode):
            return mode
    return None
