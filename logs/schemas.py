"""Channels and schemas of mavfleet's MCAP files (documented in logs/README.md).

Structured channels are JSON with JSON Schemas; where Foxglove has a well-known schema
(foxglove.LocationFix, foxglove.PoseInFrame, foxglove.Log) we use its name and fields so
Foxglove's Map, 3D and Log panels show them. MAVLink frames are stored raw, as they
travelled, with message encoding "mavlink2" and no schema.
"""

from __future__ import annotations

import json

TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
DURATION = {**TIME, "title": "duration"}
VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
COLOR = {"type": "object", "properties": {k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"}}
POSE = {"type": "object", "properties": {"position": VEC3, "orientation": QUAT}}
KEY_VALUES = {
    "type": "array",
    "items": {"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}},
}


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def _primitive(**fields: dict) -> dict:
    return {"type": "object", "properties": {"pose": POSE, **fields, "color": COLOR}}


FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform",
    "type": "object",
    "description": "The shared frame's origin to a vehicle's home frame (both NED, metres)",
    "properties": {
        "timestamp": TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": VEC3,
        "rotation": QUAT,
    },
}
POINT3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
SCENE_ENTITY = {
    "type": "object",
    "properties": {
        "timestamp": TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": KEY_VALUES,
        "arrows": _array(
            _primitive(
                **{k: {"type": "number"} for k in ("shaft_length", "shaft_diameter", "head_length", "head_diameter")}
            )
        ),
        "cubes": _array(_primitive(size=VEC3)),
        "spheres": _array(_primitive(size=VEC3)),
        "cylinders": _array(_primitive(size=VEC3, bottom_scale={"type": "number"}, top_scale={"type": "number"})),
        "lines": _array(
            _primitive(
                type={"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
                thickness={"type": "number"},
                scale_invariant={"type": "boolean"},
                points=_array(POINT3),
                colors=_array(COLOR),
                indices=_array({"type": "integer"}),
            )
        ),
        "triangles": _array(
            _primitive(points=_array(POINT3), colors=_array(COLOR), indices=_array({"type": "integer"}))
        ),
        "texts": _array(
            _primitive(
                billboard={"type": "boolean"},
                font_size={"type": "number"},
                scale_invariant={"type": "boolean"},
                text={"type": "string"},
            )
        ),
        "models": _array(
            _primitive(
                scale=VEC3,
                override_color={"type": "boolean"},
                url={"type": "string"},
                media_type={"type": "string"},
                data={"type": "string", "contentEncoding": "base64"},
            )
        ),
    },
}
SCENE_UPDATE = {
    "title": "foxglove.SceneUpdate",
    "type": "object",
    "description": "The scenario's reference path and the formation's slots, shared frame",
    "properties": {
        "deletions": _array(
            {
                "type": "object",
                "properties": {"timestamp": TIME, "type": {"type": "integer"}, "id": {"type": "string"}},
            }
        ),
        "entities": _array(SCENE_ENTITY),
    },
}
LOG = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": TIME,
        "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}
VEHICLE_STATE = {
    "title": "mavfleet.VehicleState",
    "type": "object",
    "description": "Ground truth and rotor commands at the control rate. SI units, NED, body FRD.",
    "properties": {
        "time_us": {"type": "integer", "description": "simulation time since boot"},
        "position_ned_m": {"type": "array", "items": {"type": "number"}, "description": "from the vehicle's home"},
        "velocity_ned_m_s": {"type": "array", "items": {"type": "number"}},
        "euler_rad": {"type": "array", "items": {"type": "number"}, "description": "roll, pitch, yaw"},
        "rates_frd_rad_s": {"type": "array", "items": {"type": "number"}},
        "lat_deg": {"type": "number"},
        "lon_deg": {"type": "number"},
        "alt_m": {"type": "number"},
        "rotor_rpm": {"type": "array", "items": {"type": "number"}},
        "rotor_commands": {"type": "array", "items": {"type": "number"}, "description": "0..1"},
        "on_ground": {"type": "boolean"},
        "armed": {"type": "boolean"},
        "mode": {"type": "string", "description": "PX4 mode name"},
        "euler_sp_rad": {
            "type": ["array", "null"],
            "items": {"type": ["number", "null"]},
            "description": "attitude setpoint: roll, pitch, yaw",
        },
        "rates_sp_frd_rad_s": {"type": ["array", "null"], "items": {"type": ["number", "null"]}},
        "velocity_sp_ned_m_s": {
            "type": ["array", "null"],
            "items": {"type": ["number", "null"]},
            "description": "the trajectory setpoint's velocity; null on a free axis",
        },
    },
}

FORMATION_TICK = {
    "title": "mavfleet.FormationTick",
    "description": "One formation agent tick, shared frame (NED m, m/s); estimated_error_m is eq. (24) on the "
    "vehicles' own estimates (what the agent acts on), not the formation error, which comes from ground truth",
    "type": "object",
    "properties": {
        "vehicle": {"type": "integer"},
        "time_us": {"type": "integer", "description": "the vehicle's clock (us since boot)"},
        "mission_time_s": {"type": "number"},
        "position_ned_m": {"type": "array", "items": {"type": "number"}},
        "estimated_error_m": {"type": "array", "items": {"type": "number"}},
        "command_ne_m_s": {"type": "array", "items": {"type": "number"}},
        "solve_ms": {"type": "number"},
        "status": {"type": "integer"},
    },
}
SCHEMAS = {s["title"]: s for s in (LOG, FRAME_TRANSFORM, SCENE_UPDATE, VEHICLE_STATE, FORMATION_TICK)}
SHARED_FRAME = "shared_ned"  # the scenario's (or the fleet's) origin, NED
FRAME_ENCODING = "mavlink2"

# MAVLink severity (0 emergency .. 7 debug) to foxglove.Log level
LOG_LEVEL = {0: 5, 1: 5, 2: 4, 3: 4, 4: 3, 5: 2, 6: 2, 7: 1}


def schema_bytes(title: str) -> bytes:
    return json.dumps(SCHEMAS[title]).encode()


def frame_topic(sysid: int, link: str, direction: str) -> str:
    """Raw MAVLink frames of one vehicle's link, direction "in" (to the vehicle) or "out"."""
    return f"/vehicle{sysid}/mavlink/{link}/{direction}"


def state_topic(sysid: int) -> str:
    return f"/vehicle{sysid}/state"


def location_topic(sysid: int) -> str:
    return f"/vehicle{sysid}/location"


def pose_topic(sysid: int) -> str:
    return f"/vehicle{sysid}/pose"


def formation_topic(sysid: int) -> str:
    return f"/formation/vehicle{sysid}"


def events_topic(sysid: int) -> str:
    return f"/vehicle{sysid}/events"


def home_frame(sysid: int) -> str:
    return f"vehicle{sysid}_home_ned"


TRANSFORMS_TOPIC = "/tf"  # foxglove.FrameTransform: the shared frame to each vehicle's home frame, 1 Hz
SCENE_TOPIC = "/formation/scene"  # foxglove.SceneUpdate: the reference path and the slots
WORLD_SCENE_TOPIC = "/world/scene"  # foxglove.SceneUpdate: the actors (mavfleet.sitl.world)
FOREVER = {"sec": 0, "nsec": 0}  # a SceneEntity lifetime of 0: until replaced or deleted


def stamp(time_us: int) -> dict[str, int]:
    """Foxglove's JSON time, {sec, nsec}, from integer microseconds."""
    return {"sec": time_us // 1_000_000, "nsec": (time_us % 1_000_000) * 1000}


def scene_entity(time_us: int, entity_id: str, **primitives: list) -> dict:
    """A foxglove.SceneEntity in the shared frame, kept until replaced: primitives by kind (cubes=[...], ...)."""
    entity = {"timestamp": stamp(time_us), "frame_id": SHARED_FRAME, "id": entity_id, "lifetime": FOREVER,
              "frame_locked": False, "metadata": []}  # fmt: skip
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.get(kind, [])
    return entity
