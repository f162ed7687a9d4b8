"""Actors of the world: obstacles that stand, move on a schedule, or are pushed about.

    [[actor]]                                   # in a scenario (or `mavfleet sitl --scenario`)
    name = "pillar"
    shape = "capsule"                           # box (size_m), ellipsoid (radii_m), capsule (radius_m, length_m)
    radius_m = 0.3
    length_m = 6.0
    position_ned_m = [10.0, -3.0, -3.0]         # the shape's centre, shared NED frame (m)
    kind = "static"                             # static | kinematic | dynamic

A kinematic actor moves along timed `waypoints = [{t_s = 0, position_ned_m = [...]}, ...]` (straight
lines between them, held before the first and after the last) or at a constant `velocity_ned_m_s`
from its position at t = 0. A dynamic actor is a free rigid body of `mass_kg` (uniform density)
that gravity, the ground and the vehicles push. Times are simulation seconds since the vehicles
booted (the log's clock); attitudes `roll_deg`, `pitch_deg`, `yaw_deg` turn the shape from the
shared frame (z-y-x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mavfleet.sitl.world.shapes import Shape, rotation_from_euler

KINDS = ("static", "kinematic", "dynamic")
ACTOR_KEYS = {"name", "shape", "size_m", "radii_m", "radius_m", "length_m", "position_ned_m", "roll_deg",
              "pitch_deg", "yaw_deg", "kind", "waypoints", "velocity_ned_m_s", "mass_kg", "color"}  # fmt: skip
WAYPOINT_KEYS = {"t_s", "position_ned_m"}
DEFAULT_COLOR = (0.55, 0.55, 0.6, 1.0)


@dataclass(frozen=True)
class Waypoint:
    t_s: float
    position_ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class ActorSpec:
    """One actor as a scenario gives it (see the module's docstring for the keys and units)."""

    name: str
    shape: Shape
    position_ned_m: tuple[float, float, float]
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw
    kind: str = "static"
    waypoints: tuple[Waypoint, ...] = ()
    velocity_ned_m_s: tuple[float, float, float] | None = None
    mass_kg: float | None = None
    color: tuple[float, float, float, float] = DEFAULT_COLOR

    @property
    def rotation(self) -> np.ndarray:
        return rotation_from_euler(*self.euler_rad)


def _numbers(value: Any, n: int, key: str, what: str = "finite numbers") -> tuple[float, ...]:
    ok = isinstance(value, (list, tuple)) and len(value) == n
    ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise ValueError(f"{key} = {value!r}: must be {n} {what}")
    return tuple(float(v) for v in value)


def _number(value: Any, key: str, low: float = -math.inf, positive: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < low or (positive and value <= 0):
        bound = "> 0" if positive else f">= {low:g}" if low > -math.inf else "finite"
        raise ValueError(f"{key} = {value!r}: must be a number {bound}")
    return float(value)


def parse_actor(table: dict, where: str) -> ActorSpec:
    """One [[actor]] table; errors name the key (`where` is its prefix, e.g. "actor[0].")."""
    if not isinstance(table, dict):
        raise ValueError(f"{where[:-1]}: must be a table")
    for key in table:
        if key not in ACTOR_KEYS:
            raise ValueError(f"{where}{key}: unknown key (known: {', '.join(sorted(ACTOR_KEYS))})")
    name = table.get("name", where.rstrip("."))
    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}name = {name!r}: must be a non-empty string")
    shape = _shape(table, where)
    waypoints = _waypoints(table.get("waypoints", []), where)
    if "position_ned_m" in table:
        position = _numbers(table["position_ned_m"], 3, f"{where}position_ned_m")
    elif waypoints:
        position = waypoints[0].position_ned_m
    else:
        raise ValueError(f"{where}position_ned_m: missing (the shape's centre, [N, E, D] m in the shared frame)")
    euler = tuple(
        math.radians(_number(table.get(f"{a}_deg", 0.0), f"{where}{a}_deg")) for a in ("roll", "pitch", "yaw")
    )
    kind = table.get("kind", "static")
    if kind not in KINDS:
        raise ValueError(f"{where}kind = {kind!r}: must be one of {', '.join(KINDS)}")
    moves = [k for k in ("waypoints", "velocity_ned_m_s") if k in table]
    if kind == "kinematic" and len(moves) != 1:
        raise ValueError(
            f"{where}kind = 'kinematic': needs one of waypoints or velocity_ned_m_s, got {moves or 'none'}"
        )
    if kind != "kinematic" and moves:
        raise ValueError(f"{where}{moves[0]}: only a kinematic actor moves on a schedule (kind = {kind!r})")
    if kind == "dynamic" and "mass_kg" not in table:
        raise ValueError(f"{where}mass_kg: missing (a dynamic actor is a rigid body of this mass, kg)")
    if kind != "dynamic" and "mass_kg" in table:
        raise ValueError(f"{where}mass_kg: only a dynamic actor has a mass (kind = {kind!r})")
    mass = _number(table["mass_kg"], f"{where}mass_kg", positive=True) if "mass_kg" in table else None
    color = _numbers(table.get("color", DEFAULT_COLOR), 4, f"{where}color", "numbers in [0, 1] (r, g, b, a)")
    if not all(0.0 <= c <= 1.0 for c in color):
        raise ValueError(f"{where}color = {table['color']!r}: must be 4 numbers in [0, 1] (r, g, b, a)")
    velocity = (
        _numbers(table["velocity_ned_m_s"], 3, f"{where}velocity_ned_m_s") if "velocity_ned_m_s" in table else None
    )
    return ActorSpec(name, shape, position, euler, kind, waypoints, velocity, mass, color)  # type: ignore[arg-type]


def _shape(table: dict, where: str) -> Shape:
    kind = table.get("shape")
    keys = {"box": ("size_m",), "ellipsoid": ("radii_m",), "capsule": ("radius_m", "length_m")}
    if kind not in keys:
        raise ValueError(f"{where}shape = {kind!r}: must be one of box, ellipsoid, capsule")
    for other in {"size_m", "radii_m", "radius_m", "length_m"} - set(keys[kind]):
        if other in table:
            raise ValueError(f"{where}{other}: not a dimension of a {kind} ({', '.join(keys[kind])})")
    for need in keys[kind]:
        if need not in table:
            raise ValueError(f"{where}{need}: missing (the {kind}'s {need[:-2].replace('_', ' ')}, m)")
    if kind == "capsule":
        r = _number(table["radius_m"], f"{where}radius_m", positive=True)
        length = _number(table["length_m"], f"{where}length_m", low=0.0)
        return Shape.capsule(r, length)
    key = keys[kind][0]
    size = _numbers(table[key], 3, f"{where}{key}", "numbers > 0 (m)")
    if min(size) <= 0:
        raise ValueError(f"{where}{key} = {table[key]!r}: must be 3 numbers > 0 (m)")
    return Shape(kind, size)  # type: ignore[arg-type]


def _waypoints(rows: Any, where: str) -> tuple[Waypoint, ...]:
    if not isinstance(rows, list):
        raise ValueError(f"{where}waypoints = {rows!r}: must be a list of {{t_s, position_ned_m}}")
    out: list[Waypoint] = []
    for i, row in enumerate(rows):
        key = f"{where}waypoints[{i}]"
        if not isinstance(row, dict) or set(row) != WAYPOINT_KEYS:
            raise ValueError(f"{key} = {row!r}: must be {{t_s = ..., position_ned_m = [N, E, D]}}")
        t = _number(row["t_s"], f"{key}.t_s", low=0.0)
        if out and t <= out[-1].t_s:
            raise ValueError(f"{key}.t_s = {t:g}: must come after the previous waypoint's {out[-1].t_s:g} s")
        out.append(Waypoint(t, _numbers(row["position_ned_m"], 3, f"{key}.position_ned_m")))  # type: ignore[arg-type]
    if rows and len(out) < 2:
        raise ValueError(f"{where}waypoints: needs at least two (a path between them)")
    return tuple(out)


@dataclass
class BodyState:
    """A rigid body's state in the shared frame: position and velocity (NED m, m/s), rotation body->NED,
    angular velocity (NED rad/s)."""

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))


def kinematic_state(spec: ActorSpec, t_s: float) -> BodyState:
    """Where a static or kinematic actor is at simulation time t_s, and how fast it moves."""
    if spec.velocity_ned_m_s is not None:
        v = np.array(spec.velocity_ned_m_s)
        return BodyState(np.array(spec.position_ned_m) + v * t_s, v, spec.rotation)
    if not spec.waypoints:
        return BodyState(np.array(spec.position_ned_m), np.zeros(3), spec.rotation)
    w = spec.waypoints
    if t_s <= w[0].t_s:
        return BodyState(np.array(w[0].position_ned_m), np.zeros(3), spec.rotation)
    for a, b in zip(w, w[1:], strict=False):
        if t_s < b.t_s:
            pa, pb = np.array(a.position_ned_m), np.array(b.position_ned_m)
            v = (pb - pa) / (b.t_s - a.t_s)
            return BodyState(pa + v * (t_s - a.t_s), v, spec.rotation)
    return BodyState(np.array(w[-1].position_ned_m), np.zeros(3), spec.rotation)
