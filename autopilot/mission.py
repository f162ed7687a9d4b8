"""Mission items, as MAVLink's MAV_CMD_NAV_* and DO_CHANGE_SPEED, in the local NED frame."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from mavfleet.autopilot.mathutil import NAN


class ItemKind(Enum):
    WAYPOINT = 16  # MAV_CMD_NAV_WAYPOINT
    LOITER_TIME = 19  # MAV_CMD_NAV_LOITER_TIME
    RETURN_TO_LAUNCH = 20  # MAV_CMD_NAV_RETURN_TO_LAUNCH
    LAND = 21  # MAV_CMD_NAV_LAND
    TAKEOFF = 22  # MAV_CMD_NAV_TAKEOFF
    DELAY = 93  # MAV_CMD_NAV_DELAY: hold where the vehicle is for hold_s
    CHANGE_SPEED = 178  # MAV_CMD_DO_CHANGE_SPEED
    LOITER_UNLIM = 17  # MAV_CMD_NAV_LOITER_UNLIM: fly to the point and hold there until told otherwise
    JUMP = 177  # MAV_CMD_DO_JUMP: continue at item jump_index, repeat times


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One item. Position is local NED (m); NaN components keep the current value.

    hold_s: time to stay at a waypoint after reaching it (LOITER_TIME uses it too).
    acceptance_m: reach radius; NaN takes NAV_ACC_RAD. speed_m_s: for CHANGE_SPEED.
    """

    kind: ItemKind
    position_ned_m: tuple[float, float, float] = (NAN, NAN, NAN)
    hold_s: float = 0.0
    acceptance_m: float = NAN
    yaw_rad: float = NAN
    speed_m_s: float = NAN
    jump_index: int = -1  # JUMP: the autopilot item to continue at
    repeat: int = 0  # JUMP: how many times

    def __post_init__(self) -> None:
        if len(self.position_ned_m) != 3 or any(math.isinf(c) for c in self.position_ned_m):
            raise ValueError(f"mission item position must be 3 finite-or-NaN numbers, got {self.position_ned_m!r}")
        if not (self.hold_s >= 0 and math.isfinite(self.hold_s)):
            raise ValueError(f"mission item hold_s must be >= 0, got {self.hold_s!r}")
        if not (math.isnan(self.acceptance_m) or self.acceptance_m > 0):
            raise ValueError(f"mission item acceptance_m must be > 0, got {self.acceptance_m!r}")
        if self.kind is ItemKind.CHANGE_SPEED and not (self.speed_m_s > 0 and math.isfinite(self.speed_m_s)):
            raise ValueError(f"CHANGE_SPEED needs speed_m_s > 0, got {self.speed_m_s!r}")
        if self.kind is ItemKind.JUMP and not (self.jump_index >= 0 and self.repeat >= 0):
            raise ValueError(f"JUMP needs jump_index >= 0 and repeat >= 0, got {self.jump_index}, {self.repeat}")
        if self.kind in (ItemKind.WAYPOINT, ItemKind.LOITER_TIME, ItemKind.LOITER_UNLIM) and any(
            math.isnan(c) for c in self.position_ned_m[:2]
        ):
            raise ValueError(f"{self.kind.name} needs north and east, got {self.position_ned_m!r}")

    @classmethod
    def waypoint(cls, north: float, east: float, down: float, hold_s: float = 0.0, **kw) -> MissionItem:
        return cls(ItemKind.WAYPOINT, (north, east, down), hold_s, **kw)
