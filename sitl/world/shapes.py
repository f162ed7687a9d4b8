"""Collision shapes and poses of the world (Benini et al. 2012, section 2: boxes, ellipsoids, capsules).

A shape is centred on its body's origin and axis-aligned in its body frame (FRD for a vehicle;
for an actor the frame its yaw/pitch/roll turn from the shared NED frame). Sizes are metres:
a box's full edge lengths, an ellipsoid's three semi-axes, a capsule's radius and the length of
its axis between the two hemisphere centres (the axis is the body z: a pillar stands upright).

Narrow-phase queries go to FCL (python-fcl: GJK/EPA on the exact convex shapes, signed distance
and penetration depth); the contact with the ground is closed form (mavfleet.sitl.world.world).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import fcl
import numpy as np

SHAPES = ("box", "ellipsoid", "capsule")


@dataclass(frozen=True)
class Shape:
    """kind: box (size_m = edge lengths x, y, z), ellipsoid (size_m = semi-axes x, y, z) or capsule
    (size_m = (radius, radius, axis length)); all in m, in the body frame."""

    kind: str
    size_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in SHAPES:
            raise ValueError(f"shape = {self.kind!r}: must be one of {', '.join(SHAPES)}")
        if len(self.size_m) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in self.size_m):
            raise ValueError(f"{self.kind} size {self.size_m!r}: must be three finite numbers (m)")
        low = 0.0 if self.kind == "capsule" else 1e-3  # a capsule of length 0 is a sphere
        if min(self.size_m[:2]) < 1e-3 or self.size_m[2] < low:
            raise ValueError(f"{self.kind} size {list(self.size_m)}: every dimension must be >= 1 mm")

    @classmethod
    def box(cls, x: float, y: float, z: float) -> Shape:
        return cls("box", (x, y, z))

    @classmethod
    def ellipsoid(cls, a: float, b: float, c: float) -> Shape:
        return cls("ellipsoid", (a, b, c))

    @classmethod
    def capsule(cls, radius: float, length: float) -> Shape:
        return cls("capsule", (radius, radius, length))

    @property
    def bounding_radius_m(self) -> float:
        """The radius of the smallest sphere about the origin that holds the shape."""
        x, y, z = self.size_m
        if self.kind == "box":
            return 0.5 * math.sqrt(x * x + y * y + z * z)
        if self.kind == "ellipsoid":
            return max(x, y, z)
        return x + 0.5 * z

    def aabb_half_m(self, rotation: np.ndarray) -> np.ndarray:
        """Half the extents (m) of the shape's axis-aligned box in the frame `rotation` turns it into."""
        x, y, z = self.size_m
        if self.kind == "box":
            return np.abs(rotation) @ (np.array([x, y, z]) / 2)
        if self.kind == "ellipsoid":
            return np.sqrt((rotation * np.array([x, y, z])) ** 2 @ np.ones(3))
        return np.abs(rotation[:, 2]) * z / 2 + x

    def volume_m3(self) -> float:
        x, y, z = self.size_m
        if self.kind == "box":
            return x * y * z
        if self.kind == "ellipsoid":
            return 4.0 / 3.0 * math.pi * x * y * z
        return math.pi * x * x * z + 4.0 / 3.0 * math.pi * x**3

    def inertia_kg_m2(self, mass_kg: float) -> tuple[float, float, float]:
        """Principal moments (body x, y, z) of a solid of uniform density (the capsule's as a cylinder of
        its full length: within 10 % for the proportions of a pillar or a barrel)."""
        x, y, z = self.size_m
        if self.kind == "box":
            return (mass_kg * (y * y + z * z) / 12, mass_kg * (x * x + z * z) / 12, mass_kg * (x * x + y * y) / 12)
        if self.kind == "ellipsoid":
            return (mass_kg * (y * y + z * z) / 5, mass_kg * (x * x + z * z) / 5, mass_kg * (x * x + y * y) / 5)
        h = z + 2 * x
        side = mass_kg * (3 * x * x + h * h) / 12
        return (side, side, mass_kg * x * x / 2)

    def fcl_geometry(self):
        x, y, z = self.size_m
        if self.kind == "box":
            return fcl.Box(x, y, z)
        if self.kind == "ellipsoid":
            return fcl.Ellipsoid(x, y, z)
        return fcl.Capsule(x, z) if z > 0 else fcl.Sphere(x)


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body to shared NED (z-y-x Euler angles, rad): v_ned = R @ v_body."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])  # fmt: skip


def quaternion_xyzw(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix as the (x, y, z, w) quaternion Foxglove's poses take."""
    m = rotation
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return (x, y, z, w)
