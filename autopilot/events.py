"""Events the flight software reports (arming, mode changes, refusals, failsafes)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Severity(IntEnum):
    """MAVLink MAV_SEVERITY values."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class ArmDisarmReason(IntEnum):
    """Why the vehicle armed or disarmed: PX4's arm_disarm_reason_t (src/lib/events/enums.json), said as PX4's
    Commander says it ("Armed by external command")."""

    TRANSITION_TO_STANDBY = 0
    RC_STICK = 1
    RC_SWITCH = 2
    COMMAND_INTERNAL = 3
    COMMAND_EXTERNAL = 4
    MISSION_START = 5
    AUTO_DISARM_LAND = 6
    AUTO_DISARM_PREFLIGHT = 7
    KILL_SWITCH = 8
    LOCKDOWN = 9
    FAILURE_DETECTOR = 10
    SHUTDOWN = 11
    UNIT_TEST = 12
    RC_BUTTON = 13
    FAILSAFE = 14

    @property
    def text(self) -> str:
        return ARM_DISARM_REASON_TEXT[self]


ARM_DISARM_REASON_TEXT = {
    ArmDisarmReason.TRANSITION_TO_STANDBY: "Transition to standby",
    ArmDisarmReason.RC_STICK: "RC",
    ArmDisarmReason.RC_SWITCH: "RC (switch)",
    ArmDisarmReason.COMMAND_INTERNAL: "internal command",
    ArmDisarmReason.COMMAND_EXTERNAL: "external command",
    ArmDisarmReason.MISSION_START: "mission start",
    ArmDisarmReason.AUTO_DISARM_LAND: "landing",
    ArmDisarmReason.AUTO_DISARM_PREFLIGHT: "auto preflight disarming",
    ArmDisarmReason.KILL_SWITCH: "kill switch",
    ArmDisarmReason.LOCKDOWN: "lockdown",
    ArmDisarmReason.FAILURE_DETECTOR: "failure detector",
    ArmDisarmReason.SHUTDOWN: "shutdown request",
    ArmDisarmReason.UNIT_TEST: "unit tests",
    ArmDisarmReason.RC_BUTTON: "RC (button)",
    ArmDisarmReason.FAILSAFE: "failsafe",
}


class EventLogLevel(IntEnum):
    """An event's log level: libevents' LogLevel (PX4's events::Log), MAV_SEVERITY's values up to DEBUG."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7
    PROTOCOL = 8  # the health and arming-check summaries: for the protocol, not to show
    DISABLED = 9


class FailsafeAction(IntEnum):
    """What a failsafe does: PX4's failsafe_action_t (src/lib/events/enums.json, the framework's Action), with its
    description as a failsafe event says it ("switching to RTL")."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTRL = 2
    FALLBACK_ALTCTRL = 3
    FALLBACK_STABILIZED = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10

    @property
    def text(self) -> str:
        return FAILSAFE_ACTION_TEXT[self]


FAILSAFE_ACTION_TEXT = {
    FailsafeAction.NONE: "", FailsafeAction.WARN: "warning",
    FailsafeAction.FALLBACK_POSCTRL: "fallback to position control",
    FailsafeAction.FALLBACK_ALTCTRL: "fallback to altitude control",
    FailsafeAction.FALLBACK_STABILIZED: "fallback to stabilized",
    FailsafeAction.HOLD: "hold", FailsafeAction.RTL: "RTL", FailsafeAction.LAND: "land",
    FailsafeAction.DESCEND: "descend", FailsafeAction.DISARM: "disarm", FailsafeAction.TERMINATE: "terminate",
}  # fmt: skip


class FailsafeCause(IntEnum):
    """Why a failsafe acts: PX4's failsafe_cause_t (src/lib/events/enums.json); GENERIC for the mode fallbacks and
    the checks that give no cause of their own (the geofence)."""

    GENERIC = 0
    MANUAL_CONTROL_LOSS = 1
    GCS_CONNECTION_LOSS = 2
    LOW_BATTERY_LEVEL = 3
    CRITICAL_BATTERY_LEVEL = 4
    EMERGENCY_BATTERY_LEVEL = 5
    LOW_REMAINING_FLIGHT_TIME = 6

    @property
    def text(self) -> str:
        return FAILSAFE_CAUSE_TEXT[self]


FAILSAFE_CAUSE_TEXT = {
    FailsafeCause.GENERIC: "", FailsafeCause.MANUAL_CONTROL_LOSS: "manual control loss",
    FailsafeCause.GCS_CONNECTION_LOSS: "GCS connection loss", FailsafeCause.LOW_BATTERY_LEVEL: "low battery level",
    FailsafeCause.CRITICAL_BATTERY_LEVEL: "critical battery level",
    FailsafeCause.EMERGENCY_BATTERY_LEVEL: "emergency battery level",
    FailsafeCause.LOW_REMAINING_FLIGHT_TIME: "low remaining flight time",
}  # fmt: skip


@dataclass(frozen=True, slots=True)
class Px4Event:
    """One of PX4's events (mavlink.events_metadata.EVENTS names them): its name, its arguments' values in order,
    its log level, and the level PX4 logs it at internally (events::LogInternal) when that differs."""

    name: str
    arguments: tuple[int, ...] = ()
    log_level: EventLogLevel = EventLogLevel.INFO
    internal_log_level: EventLogLevel | None = None  # None: the log level


@dataclass(frozen=True, slots=True)
class Event:
    time_us: int
    severity: Severity
    text: str
    internal: bool = False  # for the log only, not sent as STATUSTEXT (PX4's LogInternal: a mode change)
    px4: Px4Event | None = None  # the event PX4 sends for it besides the text (the events protocol)


class CommandResult(IntEnum):
    """MAVLink MAV_RESULT values, so the endpoint can answer COMMAND_ACK directly."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


@dataclass(frozen=True, slots=True)
class Reply:
    """A request's answer: its MAV_RESULT, why when it is refused, and whether that was already reported."""

    result: CommandResult
    reason: str = ""
    reported: bool = False  # the reason went out as an event already: do not say it twice
    quiet: bool = False  # a routine "no" (a message this vehicle does not have): no STATUSTEXT, not counted

    @property
    def ok(self) -> bool:
        return self.result is CommandResult.ACCEPTED


ACCEPTED = Reply(CommandResult.ACCEPTED)
