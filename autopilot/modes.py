"""Flight modes with PX4's custom_mode encoding (main mode, sub mode)."""

from __future__ import annotations

from enum import Enum

# PX4 px4_custom_mode.h
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6


class FlightMode(Enum):
    POSCTL = (PX4_MAIN_POSCTL, 0)
    OFFBOARD = (PX4_MAIN_OFFBOARD, 0)
    AUTO_TAKEOFF = (PX4_MAIN_AUTO, 2)
    AUTO_LOITER = (PX4_MAIN_AUTO, 3)
    AUTO_MISSION = (PX4_MAIN_AUTO, 4)
    AUTO_RTL = (PX4_MAIN_AUTO, 5)
    AUTO_LAND = (PX4_MAIN_AUTO, 6)

    def __init__(self, main_mode: int, sub_mode: int) -> None:
        # plain attributes, not properties: the state record reads the label every control tick
        self.main_mode = main_mode
        self.sub_mode = sub_mode
        self.custom_mode = (main_mode << 16) | (sub_mode << 24)  # HEARTBEAT: main mode in bits 16-23, sub 24-31
        self.label = self._name_.replace("_", ".", 1)  # PX4's name, e.g. AUTO.LOITER
