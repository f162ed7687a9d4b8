"""The vehicle's plans as they travelled over MAVLink, owned in one place.

The mission protocol writes them; the command service (MISSION_START, DO_SET_MODE to resume)
and telemetry (MISSION_CURRENT) read them. The store maps the uploaded mission's sequence
numbers to the autopilot's mission items (items that carry nothing for the autopilot, such as
a DO_CHANGE_SPEED without a speed, have no autopilot item).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.commander import Commander
from mavfleet.autopilot.modes import FlightMode

M = mavlink
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)


@dataclass(frozen=True, slots=True)
class RawItem:
    """A mission item as it travelled (echoed on download); x, y are degE7, z m."""

    frame: int
    command: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


class MissionStore:
    def __init__(self, commander: Commander) -> None:
        self._commander = commander
        self.plans: dict[int, list[RawItem]] = {t: [] for t in MISSION_TYPES}
        self.seq_map: list[int] = []  # uploaded seq of each autopilot mission item

    def plan(self, mission_type: int) -> list[RawItem]:
        return self.plans.get(mission_type, [])

    def mavlink_seq(self, local_index: int) -> int:
        """The uploaded item's seq for an autopilot mission index."""
        if not self.seq_map:
            return local_index
        return self.seq_map[min(local_index, len(self.seq_map) - 1)]

    def local_index(self, seq: int) -> int:
        """The autopilot mission index of an uploaded item's seq (the next one that has an index)."""
        for i, s in enumerate(self.seq_map):
            if s >= seq:
                return i
        return max(0, len(self.seq_map) - 1)

    def current_state(self) -> tuple[int, int, int]:
        """(seq, total, MISSION_STATE) for MISSION_CURRENT."""
        plan = self.plans[M.MAV_MISSION_TYPE_MISSION]
        if not plan:
            return 0, 0, M.MISSION_STATE_NO_MISSION
        task = self._commander.mission_task
        if task is None:
            return 0, len(plan), M.MISSION_STATE_NOT_STARTED
        seq = min(self.mavlink_seq(task.progress.current), len(plan) - 1)
        if task.progress.finished:
            return len(plan) - 1, len(plan), M.MISSION_STATE_COMPLETE
        state = M.MISSION_STATE_ACTIVE if self._commander.mode is FlightMode.AUTO_MISSION else M.MISSION_STATE_PAUSED
        return seq, len(plan), state
