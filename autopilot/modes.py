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

    @property
    def main_mode(self) -> int:
        return self.value[0]

    @property
    def sub_mode(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
        return (self.main_mode << 16) | (self.sub_mode << 24)

    @property
    def label(self) -> str:
        """PX4's name, e.g. AUTO.LOITER."""
        return self.name.replace("_", ".", 1)
