"""The geofence: inclusion and exclusion polygons and circles (MAVLink's fence protocol), and PX4's limits
GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home.

As PX4's navigator/geofence.cpp: the vehicle must be inside every inclusion zone and outside every
exclusion zone. Zones are built from the uploaded fence items (MAV_CMD_NAV_FENCE_*; a polygon is
param1 consecutive vertices of one kind) and checked at upload: a polygon of fewer than three
vertices, or whose items disagree on the count, is MAV_MISSION_INVALID_PARAM1 (as PX4); a circle's
radius must be > 0 (INVALID_PARAM1); a polygon whose edges cross, or a fence that keeps home out,
is MAV_MISSION_ERROR (PX4 has no narrower code), each with a STATUSTEXT saying which.
Positions are local NED metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

POLYGON_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = M.MAV_CMD_NAV_FENCE_RETURN_POINT

Point = tuple[float, float]  # north, east m


class FenceError(ValueError):
    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code


@dataclass
class Geofence:
    polygons: list[tuple[bool, list[Point]]] = field(default_factory=list)  # (inclusion, vertices)
    circles: list[tuple[bool, Point, float]] = field(default_factory=list)  # (inclusion, centre, radius m)

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles

    def breach(self, p: Point) -> str | None:
        """Why the point is outside the fence, or None."""
        for inclusion, vertices in self.polygons:
            if inside_polygon(p, vertices) != inclusion:
                return "outside an inclusion polygon" if inclusion else "inside an exclusion polygon"
        for inclusion, centre, radius in self.circles:
            if (math.dist(p, centre) <= radius) != inclusion:
                return "outside an inclusion circle" if inclusion else "inside an exclusion circle"
        return None


def build(items: list[tuple[int, float, Point]], home: Point | None) -> Geofence:
    """Zones from (command, param1, local point) in upload order; FenceError (code, reason) if invalid."""
    fence = Geofence()
    i = 0
    while i < len(items):
        command, p1, point = items[i]
        if command in (POLYGON_IN, POLYGON_OUT):
            count = int(p1) if math.isfinite(p1) and p1 == int(p1) else 0
            if count < 3:
                raise FenceError(M.MAV_MISSION_INVALID_PARAM1, f"fence item {i}: a polygon needs 3 or more vertices")
            group = items[i : i + count]
            if len(group) < count or any(c != command or q != p1 for c, q, _ in group):
                raise FenceError(M.MAV_MISSION_INVALID_PARAM1, f"fence item {i}: polygon of {count} vertices is not "
                                 f"followed by {count} vertices of the same kind")  # fmt: skip
            vertices = [pt for _, _, pt in group]
            if self_intersects(vertices):
                raise FenceError(M.MAV_MISSION_ERROR, f"fence item {i}: the polygon's edges cross")
            fence.polygons.append((command == POLYGON_IN, vertices))
            i += count
        elif command in (CIRCLE_IN, CIRCLE_OUT):
            if not (math.isfinite(p1) and p1 > 0):
                raise FenceError(M.MAV_MISSION_INVALID_PARAM1, f"fence item {i}: circle radius {p1} must be > 0")
            fence.circles.append((command == CIRCLE_IN, point, p1))
            i += 1
        else:  # a return point: kept by the plan, not a zone
            i += 1
    if home is not None and (why := fence.breach(home)) is not None:
        raise FenceError(M.MAV_MISSION_ERROR, f"the fence keeps home out ({why})")
    return fence


def inside_polygon(p: Point, vertices: list[Point]) -> bool:
    """Ray casting (even-odd rule)."""
    x, y = p
    inside = False
    n = len(vertices)
    for k in range(n):
        (x1, y1), (x2, y2) = vertices[k], vertices[(k + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def self_intersects(vertices: list[Point]) -> bool:
    """Do two edges that do not share a vertex cross?"""
    n = len(vertices)
    edges = [(vertices[k], vertices[(k + 1) % n]) for k in range(n)]
    for a in range(n):
        for b in range(a + 1, n):
            if b == a + 1 or (a == 0 and b == n - 1):
                continue  # neighbours share a vertex
            if _cross(*edges[a], *edges[b]):
                return True
    return False


def _cross(p1: Point, p2: Point, q1: Point, q2: Point) -> bool:
    def orient(a: Point, b: Point, c: Point) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(q1, q2, p1), orient(q1, q2, p2)
    d3, d4 = orient(p1, p2, q1), orient(p1, p2, q2)
    return d1 * d2 < 0 and d3 * d4 < 0
