"""The health and arming-check report, as PX4's commander builds it (src/modules/commander/HealthAndArmingChecks).

For every flight mode the report says whether the vehicle can arm in it and whether the mode can run, and lists
the checks that fail, each with the modes it blocks and the subsystem it concerns; a ground station shows that
beside the mode selector (QGroundControl, MAVSDK's Events plugin). A mode group is the bit 1 << nav_state
(Report::getModeGroup). The checks are PX4's mode checks (checks/modeCheck.cpp), with their event names, texts,
log levels and subsystems; a failing check clears the can-arm bits of the modes that need what it checks, and
the can-run bits as modeCheck.cpp does. Our own preflight checks that PX4 has no event for (tilt, not landed)
clear every mode's can-arm bit without an entry of their own.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from mavfleet.autopilot.events import EventLogLevel
from mavfleet.autopilot.modes import NEEDS_MANUAL_CONTROL, NEEDS_POSITION, NOT_FLOWN, PREVENTS_ARMING, FlightMode

# PX4's vehicle_status NAVIGATION_STATE of each mode
NAV_STATE = {
    FlightMode.MANUAL: 0, FlightMode.ALTCTL: 1, FlightMode.POSCTL: 2, FlightMode.AUTO_MISSION: 3,
    FlightMode.AUTO_LOITER: 4, FlightMode.AUTO_RTL: 5, FlightMode.ACRO: 10, FlightMode.OFFBOARD: 14,
    FlightMode.STABILIZED: 15, FlightMode.AUTO_TAKEOFF: 17, FlightMode.AUTO_LAND: 18,
}  # fmt: skip
ALL_MODES = 0xFFFFFFFF  # NavModes::All: what a check that blocks no mode reports (Report::reportedModes)


class HealthComponent(IntEnum):
    """The bit index of PX4's health_component_t entries this vehicle reports (src/lib/events/enums.json)."""

    ABSOLUTE_PRESSURE = 1
    GPS = 3
    REMOTE_CONTROL = 7
    BATTERY = 11
    SYSTEM = 20
    MAGNETOMETER = 27
    ACCEL = 28
    GYRO = 29


PRESENT = (HealthComponent.ABSOLUTE_PRESSURE, HealthComponent.GPS, HealthComponent.BATTERY, HealthComponent.SYSTEM,
           HealthComponent.MAGNETOMETER, HealthComponent.ACCEL, HealthComponent.GYRO)  # fmt: skip


def modes_bits(modes) -> int:
    """The navigation_mode_group_t bits of the modes."""
    bits = 0
    for mode in modes:
        bits |= 1 << NAV_STATE[mode]
    return bits


@dataclass(frozen=True)
class Check:
    """One failing check as PX4 reports it: its event, the modes it blocks, the subsystem and the level."""

    event: str
    message: str
    log_level: EventLogLevel
    modes: int  # navigation_mode_group_t bits
    component: HealthComponent


class ModeCheck(NamedTuple):
    """One of PX4's mode checks (modeCheck.cpp): its event's name, its text, log level and subsystem."""

    event: str
    message: str
    log_level: EventLogLevel
    component: HealthComponent


ATTITUDE = ModeCheck("check_modes_attitude", "No valid attitude estimate", EventLogLevel.CRITICAL,
                     HealthComponent.SYSTEM)  # fmt: skip
LOCAL_POSITION = ModeCheck("check_modes_local_pos", "No valid local position estimate", EventLogLevel.ERROR,
                           HealthComponent.SYSTEM)  # fmt: skip
MISSION = ModeCheck("check_modes_mission", "No valid mission available", EventLogLevel.INFO, HealthComponent.SYSTEM)
OFFBOARD_SIGNAL = ModeCheck("check_modes_offboard_signal", "No offboard signal", EventLogLevel.ERROR,
                            HealthComponent.SYSTEM)  # fmt: skip
HOME_POSITION = ModeCheck("check_modes_home_position", "Home position not set", EventLogLevel.INFO,
                          HealthComponent.SYSTEM)  # fmt: skip
MANUAL_CONTROL = ModeCheck("check_modes_manual_control", "No manual control input", EventLogLevel.WARNING,
                           HealthComponent.REMOTE_CONTROL)  # fmt: skip
CANNOT_TAKEOFF = ModeCheck("check_modes_cannot_takeoff", "Mode not suitable for arming", EventLogLevel.INFO,
                           HealthComponent.SYSTEM)  # fmt: skip
MODE_CHECKS = (ATTITUDE, LOCAL_POSITION, MISSION, OFFBOARD_SIGNAL, HOME_POSITION, MANUAL_CONTROL, CANNOT_TAKEOFF)


@dataclass(frozen=True)
class VehicleState:
    """What the checks look at."""

    armed: bool
    mode: FlightMode
    attitude_valid: bool
    position_valid: bool
    has_mission: bool
    offboard_signal: bool
    manual_control: bool
    home_set: bool
    other_preflight_failures: bool  # a preflight check of ours without a PX4 event fails (tilt, not landed)


@dataclass(frozen=True)
class ArmingReport:
    """The report: the failing checks, the subsystems in error or warning (health_component_t bits), the modes
    the vehicle can arm in and the modes that can run (navigation_mode_group_t bits), and the subsystems
    present."""

    checks: tuple[Check, ...]
    error: int
    warning: int
    can_arm: int
    can_run: int
    present: int


def arming_report(s: VehicleState) -> ArmingReport:
    """ModeChecks::checkAndReport over the vehicle's state, as Report::armingCheckFailure and its bit clearing."""
    all_modes = modes_bits(FlightMode)
    can_arm, can_run = all_modes, all_modes & ~modes_bits(NOT_FLOWN)
    can_arm &= can_run
    checks: list[Check] = []
    error = warning = 0

    def fail(check: ModeCheck, modes: int, clears_run: bool = True, reported: int | None = None) -> None:
        """Report::armingCheckFailure for the modes that need what failed, and modeCheck.cpp's clearCanRunBits."""
        nonlocal can_arm, can_run, error, warning
        checks.append(Check(check.event, check.message, check.log_level, reported or modes or ALL_MODES,
                            check.component))  # fmt: skip
        if check.log_level <= EventLogLevel.ERROR:
            error |= 1 << check.component
        elif check.log_level <= EventLogLevel.WARNING:
            warning |= 1 << check.component
        can_arm &= ~modes
        if clears_run:
            can_run &= ~modes

    if not s.armed and s.mode in PREVENTS_ARMING:  # ModeChecks::checkArmingRequirement: the mode selected
        fail(CANNOT_TAKEOFF, modes_bits(PREVENTS_ARMING), clears_run=False)
    if not s.attitude_valid:
        fail(ATTITUDE, all_modes)
    if not s.position_valid:
        fail(LOCAL_POSITION, modes_bits(NEEDS_POSITION))
    if not s.has_mission:
        fail(MISSION, modes_bits({FlightMode.AUTO_MISSION}))
    if not s.offboard_signal:
        fail(OFFBOARD_SIGNAL, modes_bits({FlightMode.OFFBOARD}))
    if not s.home_set:
        fail(HOME_POSITION, modes_bits({FlightMode.AUTO_RTL}))
    if not s.manual_control:  # with RC allowed (COM_RC_IN_MODE not 4) a warning that blocks arming in no mode
        fail(MANUAL_CONTROL, modes_bits(NEEDS_MANUAL_CONTROL), reported=ALL_MODES)
    if s.other_preflight_failures:
        can_arm = 0
        error |= 1 << HealthComponent.SYSTEM
    return ArmingReport(tuple(checks), error, warning, can_arm, can_run, sum(1 << c for c in PRESENT))
