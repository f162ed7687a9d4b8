"""Flight modes with PX4's custom_mode encoding (main mode, sub mode), PX4's names, and what each requires.

The encoding is PX4's src/modules/commander/px4_custom_mode.h; the names are PX4's nav_state_names
(src/modules/commander/ModeUtil/ui.hpp), which its texts use ("Switching to Position is currently not
available"); the requirements are PX4's getModeRequirements (src/modules/commander/ModeUtil/
mode_requirements.cpp) for a multicopter, reduced to what this vehicle has.
"""

from __future__ import annotations

from enum import Enum

# PX4 px4_custom_mode.h
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7


class FlightMode(Enum):
    MANUAL = (PX4_MAIN_MANUAL, 0, "Manual")
    ALTCTL = (PX4_MAIN_ALTCTL, 0, "Altitude")
    POSCTL = (PX4_MAIN_POSCTL, 0, "Position")
    ACRO = (PX4_MAIN_ACRO, 0, "Acro")
    STABILIZED = (PX4_MAIN_STABILIZED, 0, "Stabilized")
    OFFBOARD = (PX4_MAIN_OFFBOARD, 0, "Offboard")
    AUTO_TAKEOFF = (PX4_MAIN_AUTO, 2, "Takeoff")
    AUTO_LOITER = (PX4_MAIN_AUTO, 3, "Hold")
    AUTO_MISSION = (PX4_MAIN_AUTO, 4, "Mission")
    AUTO_RTL = (PX4_MAIN_AUTO, 5, "Return")
    AUTO_LAND = (PX4_MAIN_AUTO, 6, "Land")

    def __init__(self, main_mode: int, sub_mode: int, px4_name: str) -> None:
        # plain attributes, not properties: the state record reads the label every control tick
        self.main_mode = main_mode
        self.sub_mode = sub_mode
        self.px4_name = px4_name  # PX4's nav_state_names, as its texts say it
        self.custom_mode = (main_mode << 16) | (sub_mode << 24)  # HEARTBEAT: main mode in bits 16-23, sub 24-31
        self.label = self._name_.replace("_", ".", 1)  # PX4's MAVLink name, e.g. AUTO.LOITER


# what each mode needs to run, after PX4's mode_requirements.cpp (multicopter)
NEEDS_POSITION = frozenset({FlightMode.POSCTL, FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_LOITER,
                            FlightMode.AUTO_MISSION, FlightMode.AUTO_RTL, FlightMode.AUTO_LAND})  # fmt: skip
NEEDS_MANUAL_CONTROL = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.ACRO,
                                  FlightMode.STABILIZED})  # fmt: skip
PREVENTS_ARMING = frozenset({FlightMode.AUTO_RTL, FlightMode.AUTO_LAND})  # mode_req_prevent_arming
# modes PX4 flies on sticks alone and this vehicle does not: a ground station may select them on the ground (PX4
# accepts any mode while disarmed), and arming or switching to them in flight is refused
NOT_FLOWN = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.ACRO, FlightMode.STABILIZED})
