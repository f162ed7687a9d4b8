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


@dataclass(frozen=True, slots=True)
class Event:
    time_us: int
    severity: Severity
    text: str
    internal: bool = False  # for the log only, not sent as STATUSTEXT (PX4's LogInternal: a mode change)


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
