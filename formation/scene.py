"""The mission for Foxglove's 3D panel: the reference path and the formation's slots, as foxglove.SceneUpdate.

    scene = FormationScene(scenario.formation)
    for tick in ticks:                      # TickRecords as the daemon emits them
        update = scene.on_tick(tick)
        if update: recorder.scene(tick.time_us, update)

Everything is in the shared frame (`shared_ned`, NED m); the recorder's foxglove.FrameTransform
places each vehicle's home frame in it. A vehicle's slot is where eq. (24) wants it: its leader's
position less the offset d, the leader being V0's reference (a slot in the formation's frame) or a
vehicle as it measured itself.
"""

from __future__ import annotations

import numpy as np

from mavfleet.formation.daemon import TickRecord
from mavfleet.formation.spec import FormationSpec
from mavfleet.logs.schemas import scene_entity

PATH_STEP_S = 0.5
SLOT_SIZE_M = 0.3
IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


class FormationScene:
    def __init__(self, spec: FormationSpec) -> None:
        self.spec = spec
        self.root = spec.root
        self._positions: dict[int, tuple[float, float, float]] = {}
        self._path_sent = False

    def on_tick(self, tick: TickRecord) -> dict | None:
        """The update to record after this tick: on each of the root's ticks, the slots (and the path once)."""
        self._positions[tick.vehicle] = tuple(tick.position_ned_m)
        if tick.vehicle != self.root:
            return None
        entities = [self._slots(tick)]
        if not self._path_sent:
            entities.insert(0, self._path(tick.time_us))
            self._path_sent = True
        return {"deletions": [], "entities": entities}

    def _path(self, time_us: int) -> dict:
        ref = self.spec.reference
        points = [ref.sample(t)[0] for t in np.arange(0.0, ref.duration_s + PATH_STEP_S, PATH_STEP_S)]
        return scene_entity(time_us, "reference", lines=[{
            "type": 0, "pose": IDENTITY, "thickness": 0.05, "scale_invariant": False,
            "points": [dict(zip("xyz", map(float, p), strict=True)) for p in points],
            "color": {"r": 0.2, "g": 0.6, "b": 1.0, "a": 1.0}, "colors": [], "indices": [],
        }])  # fmt: skip

    def _slots(self, tick: TickRecord) -> dict:
        v0 = self.spec.reference.sample(max(tick.mission_time_s, 0.0))[0]
        slots = {}
        for v in self.spec.vehicles:
            leader = v0 if v.leader == 0 else self._positions.get(v.leader)
            if leader is not None:
                slots[v.id] = (leader[0] - v.offset_m[0], leader[1] - v.offset_m[1], leader[2])
        spheres = [{
            "pose": {"position": dict(zip("xyz", map(float, p), strict=True)), "orientation": IDENTITY["orientation"]},
            "size": {"x": SLOT_SIZE_M, "y": SLOT_SIZE_M, "z": SLOT_SIZE_M},
            "color": {"r": 1.0, "g": 0.6, "b": 0.1, "a": 0.6},
        } for _, p in sorted(slots.items())]  # fmt: skip
        return scene_entity(tick.time_us, "slots", spheres=spheres)
