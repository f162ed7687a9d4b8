"""The vehicle state record in protobuf: what a fleet records at the control rate for every vehicle.

The control-rate ground truth is the largest thing a log holds (250 Hz per vehicle), and JSON cost
more than the autopilot to write (`python -m mavfleet.tools.bench.recording` measures both). Foxglove
reads protobuf with the schema the file carries (a FileDescriptorSet, MCAP's "protobuf" schema
encoding), so the state stays a plot away in Foxglove.

`encode_state` writes the protobuf wire format itself, with one struct.pack per record: every field
has a fixed width (time_us is sfixed64, the arrays are packed doubles, the booleans one byte), so a
record's layout depends only on the mode's length, the rotor count and which setpoints it has, and
each layout is compiled once. The protobuf library decodes it (`decode_state`), which is what the
tests check it against (Protocol Buffers, "Encoding": tags, packed repeated fields, fixed64).

Fields, units and frames are those of schemas.VEHICLE_STATE; a setpoint the vehicle has not got is
an empty array, and a free axis of one is NaN (JSON, which has no NaN, spelt both null): `decode_state`
gives the same dict the JSON records gave, None included.
"""

from __future__ import annotations

import math
import operator
import struct

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SCHEMA_NAME = "mavfleet.VehicleState"
ENCODING = "protobuf"

_F = descriptor_pb2.FieldDescriptorProto
# (name, type, repeated) in field-number order; never renumber: logs in the field carry them
FIELDS = (
    ("time_us", _F.TYPE_SFIXED64, False),  # simulation time since boot
    ("position_ned_m", _F.TYPE_DOUBLE, True),  # from the vehicle's home
    ("velocity_ned_m_s", _F.TYPE_DOUBLE, True),
    ("euler_rad", _F.TYPE_DOUBLE, True),  # roll, pitch, yaw
    ("rates_frd_rad_s", _F.TYPE_DOUBLE, True),
    ("lat_deg", _F.TYPE_DOUBLE, False),
    ("lon_deg", _F.TYPE_DOUBLE, False),
    ("alt_m", _F.TYPE_DOUBLE, False),  # AMSL
    ("rotor_rpm", _F.TYPE_DOUBLE, True),
    ("rotor_commands", _F.TYPE_DOUBLE, True),  # 0..1
    ("on_ground", _F.TYPE_BOOL, False),
    ("armed", _F.TYPE_BOOL, False),
    ("mode", _F.TYPE_STRING, False),  # PX4 mode name
    ("euler_sp_rad", _F.TYPE_DOUBLE, True),  # attitude setpoint: roll, pitch, yaw
    ("rates_sp_frd_rad_s", _F.TYPE_DOUBLE, True),
    ("velocity_sp_ned_m_s", _F.TYPE_DOUBLE, True),  # the trajectory setpoint's velocity; NaN on a free axis
)
SETPOINTS = ("euler_sp_rad", "rates_sp_frd_rad_s", "velocity_sp_ned_m_s")


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(name="mavfleet/vehicle_state.proto", package="mavfleet", syntax="proto3")
    msg = fdp.message_type.add(name="VehicleState")
    for number, (name, kind, repeated) in enumerate(FIELDS, 1):
        msg.field.add(name=name, number=number, type=kind, label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL)
    return fdp


_FILE = _file_descriptor()
_pool = descriptor_pool.DescriptorPool()
_pool.Add(_FILE)
VehicleState = message_factory.GetMessageClass(_pool.FindMessageTypeByName(SCHEMA_NAME))
SCHEMA_DATA = descriptor_pb2.FileDescriptorSet(file=[_FILE]).SerializeToString()


def encode_state(state: dict) -> bytes:
    """A state dict (the JSON record's shape, None for what is not there) as protobuf bytes."""
    sp = [state.get(name) for name in SETPOINTS]
    return encode_fields(
        state["time_us"], state["position_ned_m"], state["velocity_ned_m_s"], state["euler_rad"],
        state["rates_frd_rad_s"], state["lat_deg"], state["lon_deg"], state["alt_m"], state["rotor_rpm"],
        state["rotor_commands"], state["on_ground"], state["armed"], state["mode"],
        *(None if v is None else [math.nan if x is None else x for x in v] for v in sp),
    )  # fmt: skip


def encode_fields(time_us, position, velocity, euler, rates, lat, lon, alt, rpm, commands, on_ground, armed, mode,
                  euler_sp, rates_sp, velocity_sp) -> bytes:  # fmt: skip
    """The record from its values (SI, frames as FIELDS); a setpoint None when there is none, NaN on a free axis."""
    if len(rpm) != 4 or len(commands) != 4:  # not a quad: the library's encoder
        return VehicleState(time_us=time_us, position_ned_m=position, velocity_ned_m_s=velocity, euler_rad=euler,
                            rates_frd_rad_s=rates, lat_deg=lat, lon_deg=lon, alt_m=alt, rotor_rpm=rpm,
                            rotor_commands=commands, on_ground=on_ground, armed=armed, mode=mode,
                            euler_sp_rad=euler_sp or [], rates_sp_frd_rad_s=rates_sp or [],
                            velocity_sp_ned_m_s=velocity_sp or []).SerializeToString()  # fmt: skip
    key = (mode, euler_sp is not None, rates_sp is not None, velocity_sp is not None)
    layout, mode_field = _LAYOUTS.get(key) or _layout(key)
    return layout.pack(9, time_us, 0x12, 24, *position, 0x1A, 24, *velocity, 0x22, 24, *euler, 0x2A, 24, *rates,
                       0x31, lat, 0x39, lon, 0x41, alt, 0x4A, 32, *rpm, 0x52, 32, *commands, 0x58, on_ground, 0x60,
                       armed, mode_field, *((0x72, 24, *euler_sp) if key[1] else ()),
                       *((0x7A, 24, *rates_sp) if key[2] else ()),
                       *((0x82, 0x01, 24, *velocity_sp) if key[3] else ()))  # fmt: skip


# the wire layout of fields 1-12 of a quad's record, little-endian, no padding: fixed64, packed doubles,
# doubles, varint booleans; field 13 and the setpoints (fields 14-16, three packed doubles each, field 16
# with a two-byte key) follow as _layout gives them
_QUAD = "<Bq" + "BB3d" * 4 + "BdBdBd" + "BB4d" * 2 + "B?B?"
_LAYOUTS: dict[tuple[str, bool, bool, bool], tuple[struct.Struct, bytes]] = {}


def _layout(key: tuple[str, bool, bool, bool]) -> tuple[struct.Struct, bytes]:
    """The struct of a quad's record with this mode and these setpoints (each present or not), and its
    field 13 (the mode, a string: key, a one-byte length, the text); a vehicle has a handful of each."""
    mode, euler_sp, rates_sp, velocity_sp = key
    text = mode.encode()[:127]
    mode_field = bytes([0x6A, len(text)]) + text
    setpoints = ("BB3d" if euler_sp else "") + ("BB3d" if rates_sp else "") + ("BBB3d" if velocity_sp else "")
    _LAYOUTS[key] = found = (struct.Struct(f"{_QUAD}{len(mode_field)}s{setpoints}"), mode_field)
    return found


# fields 2, 4 and 6-8 of a quad's record (position, euler angles, lat, lon, alt) at their offsets, and the keys
# and lengths that say the record has that layout: what the recorder's 50 Hz pose and location are made of
_POSE = struct.Struct("<11x3d28x3d27xdxdxd")
_POSE_KEYS = operator.itemgetter(0, 9, 10, 35, 36, 61, 62, 87, 88, 113, 122, 131)
_POSE_LAYOUT = (0x09, 0x12, 24, 0x1A, 24, 0x22, 24, 0x2A, 24, 0x31, 0x39, 0x41)


def pose_fields(data: bytes) -> tuple[tuple[float, float, float], tuple[float, float, float], float, float, float]:
    """Position (NED m), euler angles (rad), lat, lon (deg) and alt (m) of a record, without decoding it all:
    read at their offsets when the record has encode_fields' layout, else through decode_state."""
    if len(data) >= _POSE.size and _POSE_KEYS(data) == _POSE_LAYOUT:
        n, e, d, roll, pitch, yaw, lat, lon, alt = _POSE.unpack_from(data)
        return (n, e, d), (roll, pitch, yaw), lat, lon, alt
    s = decode_state(data)
    return tuple(s["position_ned_m"]), tuple(s["euler_rad"]), s["lat_deg"], s["lon_deg"], s["alt_m"]  # type: ignore[return-value]


def decode_state(data: bytes) -> dict:
    """Protobuf bytes as the state dict the JSON records gave (None for a missing setpoint or a free axis)."""
    m = VehicleState.FromString(data)
    out = {
        "time_us": m.time_us,
        "position_ned_m": list(m.position_ned_m),
        "velocity_ned_m_s": list(m.velocity_ned_m_s),
        "euler_rad": list(m.euler_rad),
        "rates_frd_rad_s": list(m.rates_frd_rad_s),
        "lat_deg": m.lat_deg,
        "lon_deg": m.lon_deg,
        "alt_m": m.alt_m,
        "rotor_rpm": list(m.rotor_rpm),
        "rotor_commands": list(m.rotor_commands),
        "on_ground": m.on_ground,
        "armed": m.armed,
        "mode": m.mode,
    }
    for name in SETPOINTS:
        values = getattr(m, name)
        out[name] = [None if x != x else x for x in values] if len(values) else None
    return out
