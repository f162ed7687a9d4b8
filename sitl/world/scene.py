"""The world's actors for Foxglove's 3D panel, as foxglove.SceneUpdate in the shared frame.

    scene = WorldScene(world)
    every tick, after world.step: scene.record(record)   # ("scene", time_us, update, topic): logs.recorder's record

A box is a cube, an ellipsoid a sphere scaled to its diameters, a capsule a cylinder along its
axis with a sphere at each end. Every actor goes out at the start; then the ones that move
(kinematic, and dynamic ones that are awake), at UPDATE_US.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mavfleet.logs.schemas import WORLD_SCENE_TOPIC, scene_entity
from mavfleet.sitl.world.actors import BodyState
from mavfleet.sitl.world.shapes import Shape, quaternion_xyzw
from mavfleet.sitl.world.world import World

UPDATE_US = 100_000  # moving actors at 10 Hz


class WorldScene:
    def __init__(self, world: World) -> None:
        self.world = world
        self._sent: dict[str, tuple] = {}  # actor -> the pose last sent
        self._next_us = 0

    def update(self, time_us: int) -> dict | None:
        """The SceneUpdate due at time_us: every actor the first time, then those that moved since."""
        if time_us < self._next_us:
            return None
        self._next_us = time_us + UPDATE_US
        entities = []
        for a in self.world.actors:
            state = a.at(time_us)
            pose = (*state.position, *state.rotation.ravel())
            if self._sent.get(a.name) != pose:
                self._sent[a.name] = pose
                entities.append(actor_entity(a.name, a.shape, a.spec.color, state, time_us))
        return {"deletions": [], "entities": entities} if entities else None

    def record(self, record: Callable[[tuple], None]) -> None:
        """The update due now, if any, as a record for the log (logs.recorder.RECORD_KINDS)."""
        t = self.world.time_us
        update = self.update(t)
        if update is not None:
            record(("scene", t, update, WORLD_SCENE_TOPIC))


def actor_entity(name: str, shape: Shape, rgba: tuple[float, ...], s: BodyState, time_us: int) -> dict:
    """One actor as a SceneEntity (id: its name) at the pose s."""
    r, g, b, alpha = rgba
    color = {"r": r, "g": g, "b": b, "a": alpha}
    x, y, z = shape.size_m

    def pose(offset_body=(0.0, 0.0, 0.0)) -> dict:
        p = s.position + s.rotation @ np.array(offset_body)
        qx, qy, qz, qw = quaternion_xyzw(s.rotation)
        return {"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
                "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}  # fmt: skip

    if shape.kind == "box":
        return scene_entity(time_us, name, cubes=[{"pose": pose(), "size": {"x": x, "y": y, "z": z}, "color": color}])
    if shape.kind == "ellipsoid":
        size = {"x": 2 * x, "y": 2 * y, "z": 2 * z}
        return scene_entity(time_us, name, spheres=[{"pose": pose(), "size": size, "color": color}])
    ball = {"x": 2 * x, "y": 2 * x, "z": 2 * x}
    ends = [{"pose": pose((0.0, 0.0, k * z / 2)), "size": ball, "color": color} for k in (-1, 1)]
    body = {"pose": pose(), "size": {"x": 2 * x, "y": 2 * x, "z": z}, "bottom_scale": 1.0, "top_scale": 1.0,
            "color": color}  # fmt: skip
    return scene_entity(time_us, name, cylinders=[body], spheres=ends)
