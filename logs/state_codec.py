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
    parts = [
        _QUAD.pack(
            9,
            time_us,  # field 1, fixed64
            0x12,
            24,
            position[0],
            position[1],
            position[2],  # fields 2-5: packed doubles, 24 bytes each
            0x1A,
            24,
            velocity[0],
            velocity[1],
            velocity[2],
            0x22,
            24,
            euler[0],
            euler[1],
            euler[2],
            0x2A,
            24,
            rates[0],
            rates[1],
            rates[2],
            0x31,
            lat,
            0x39,
            lon,
            0x41,
            alt,  # fields 6-8: doubles
            0x4A,
            32,
            rpm[0],
            rpm[1],
            rpm[2],
            rpm[3],  # fields 9-10: four packed doubles
            0x52,
            32,
            commands[0],
            commands[1],
            commands[2],
            commands[3],
            0x58,
            on_ground,
            0x60,
            armed,  # fields 11-12: varint booleans
        ),  # fmt: skip
        _MODES.get(mode) or _mode_field(mode),  # field 13
    ]
    for tag, sp in ((_EULER_SP, euler_sp), (_RATES_SP, rates_sp), (_VELOCITY_SP, velocity_sp)):  # fields 14-16
        if sp is not None:
            parts.append(tag.pack(sp[0], sp[1], sp[2]))
    return b"".join(parts)


# the wire layout of fields 1-12 of a quad's record: little-endian, no padding
_QUAD = struct.Struct("<Bq" + "BB3d" * 4 + "BdBdBd" + "BB4d" * 2 + "B?B?")
_MODES: dict[str, bytes] = {}


def _mode_field(mode: str) -> bytes:
    """Field 13 (a string, length-delimited) of a mode, cached: a vehicle has a handful of modes."""
    data = mode.encode()[:127]  # a one-byte length
    _MODES[mode] = field = bytes([0x6A, len(data)]) + data
    return field


class _Setpoint:
    """A packed field of three doubles with a constant key (tag bytes and length 24)."""

    def __init__(self, number: int) -> None:
        key = (number << 3) | 2
        tag = bytes([key]) if key < 128 else bytes([(key & 0x7F) | 0x80, key >> 7])
        self._struct = struct.Struct("<3d")
        self._head = tag + bytes([24])

    def pack(self, x: float, y: float, z: float) -> bytes:
        return self._head + self._struct.pack(x, y, z)


_EULER_SP, _RATES_SP, _VELOCITY_SP = _Setpoint(14), _Setpoint(15), _Setpoint(16)


# the tag and length bytes of fields 1-12 as _QUAD unpacks them, with None where a value stands
_QUAD_KEYS = (9, None, 0x12, 24, None, None, None, 0x1A, 24, None, None, None, 0x22, 24, None, None, None,
              0x2A, 24, None, None, None, 0x31, None, 0x39, None, 0x41, None)  # fmt: skip


def pose_fields(data: bytes) -> tuple[tuple[float, float, float], tuple[float, float, float], float, float, float]:
    """Position (NED m), euler angles (rad), lat, lon (deg) and alt (m) of a record, without decoding it all:
    a quad's record read at its fixed offsets, any other through decode_state."""
    if len(data) >= _QUAD.size:
        v = _QUAD.unpack_from(data)
        if all(k is None or k == x for k, x in zip(_QUAD_KEYS, v, strict=False)):
            return (v[4], v[5], v[6]), (v[14], v[15], v[16]), v[23], v[25], v[27]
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
