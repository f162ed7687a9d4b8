"""foxglove.LocationFix and foxglove.PoseInFrame in protobuf: the 50 Hz position channels of every vehicle.

Written as JSON they cost more than any other record per vehicle (ten floats turned into text 50 times a
second); in protobuf a message is one struct.pack. The schemas are Foxglove's published ones
(foxglove-sdk's `foxglove.messages.LocationFix.get_schema()`, which a test compares them with), as
FileDescriptorSets, the MCAP "protobuf" schema encoding Foxglove reads. `decode` gives the dicts the
JSON records were, so the log tools read old and new logs alike.

Wire format (Protocol Buffers, "Encoding"): every field is written, zeros included, in field order;
google.protobuf.Timestamp's seconds and nanos are varints.
"""

from __future__ import annotations

import struct

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, text_format, timestamp_pb2

ENCODING = "protobuf"
LOCATION_FIX = "foxglove.LocationFix"
POSE_IN_FRAME = "foxglove.PoseInFrame"

_F = "label: LABEL_OPTIONAL"
_PROTOS = {
    "foxglove/Vector3.proto": ("Vector3", "", "", f"""
        field {{ name: "x" number: 1 {_F} type: TYPE_DOUBLE }}
        field {{ name: "y" number: 2 {_F} type: TYPE_DOUBLE }}
        field {{ name: "z" number: 3 {_F} type: TYPE_DOUBLE }}"""),
    "foxglove/Quaternion.proto": ("Quaternion", "", "", f"""
        field {{ name: "x" number: 1 {_F} type: TYPE_DOUBLE }}
        field {{ name: "y" number: 2 {_F} type: TYPE_DOUBLE }}
        field {{ name: "z" number: 3 {_F} type: TYPE_DOUBLE }}
        field {{ name: "w" number: 4 {_F} type: TYPE_DOUBLE }}"""),
    "foxglove/Color.proto": ("Color", "", "", f"""
        field {{ name: "r" number: 1 {_F} type: TYPE_DOUBLE }}
        field {{ name: "g" number: 2 {_F} type: TYPE_DOUBLE }}
        field {{ name: "b" number: 3 {_F} type: TYPE_DOUBLE }}
        field {{ name: "a" number: 4 {_F} type: TYPE_DOUBLE }}"""),
    "foxglove/KeyValuePair.proto": ("KeyValuePair", "", "", f"""
        field {{ name: "key" number: 1 {_F} type: TYPE_STRING }}
        field {{ name: "value" number: 2 {_F} type: TYPE_STRING }}"""),
    "foxglove/Pose.proto": ("Pose", 'dependency: "foxglove/Quaternion.proto" dependency: "foxglove/Vector3.proto"', "",
                            f"""
        field {{ name: "position" number: 1 {_F} type: TYPE_MESSAGE type_name: ".foxglove.Vector3" }}
        field {{ name: "orientation" number: 2 {_F} type: TYPE_MESSAGE type_name: ".foxglove.Quaternion" }}"""),
    "foxglove/PoseInFrame.proto": ("PoseInFrame",
                                   'dependency: "foxglove/Pose.proto" '
                                   'dependency: "google/protobuf/timestamp.proto"', "", f"""
        field {{ name: "timestamp" number: 1 {_F} type: TYPE_MESSAGE type_name: ".google.protobuf.Timestamp" }}
        field {{ name: "frame_id" number: 2 {_F} type: TYPE_STRING }}
        field {{ name: "pose" number: 3 {_F} type: TYPE_MESSAGE type_name: ".foxglove.Pose" }}"""),
    "foxglove/LocationFix.proto": ("LocationFix",
                                   'dependency: "foxglove/Color.proto" dependency: "foxglove/KeyValuePair.proto" '
                                   'dependency: "foxglove/Vector3.proto" dependency: "google/protobuf/timestamp.proto"',
                                   """
        enum_type { name: "PositionCovarianceType" value { name: "UNKNOWN" number: 0 }
                    value { name: "APPROXIMATED" number: 1 } value { name: "DIAGONAL_KNOWN" number: 2 }
                    value { name: "KNOWN" number: 3 } }
        oneof_decl { name: "_heading" } oneof_decl { name: "_velocity" } oneof_decl { name: "_color" }""", f"""
        field {{ name: "timestamp" number: 6 {_F} type: TYPE_MESSAGE type_name: ".google.protobuf.Timestamp" }}
        field {{ name: "frame_id" number: 7 {_F} type: TYPE_STRING }}
        field {{ name: "latitude" number: 1 {_F} type: TYPE_DOUBLE }}
        field {{ name: "longitude" number: 2 {_F} type: TYPE_DOUBLE }}
        field {{ name: "altitude" number: 3 {_F} type: TYPE_DOUBLE }}
        field {{ name: "position_covariance" number: 4 label: LABEL_REPEATED type: TYPE_DOUBLE }}
        field {{ name: "position_covariance_type" number: 5 {_F} type: TYPE_ENUM
                 type_name: ".foxglove.LocationFix.PositionCovarianceType" }}
        field {{ name: "heading" number: 10 {_F} type: TYPE_DOUBLE oneof_index: 0 proto3_optional: true }}
        field {{ name: "velocity" number: 11 {_F} type: TYPE_MESSAGE type_name: ".foxglove.Vector3" oneof_index: 1
                 proto3_optional: true }}
        field {{ name: "color" number: 8 {_F} type: TYPE_MESSAGE type_name: ".foxglove.Color" oneof_index: 2
                 proto3_optional: true }}
        field {{ name: "metadata" number: 9 label: LABEL_REPEATED type: TYPE_MESSAGE
                 type_name: ".foxglove.KeyValuePair" }}"""),
}  # fmt: skip
_ROOTS = {
    POSE_IN_FRAME: ("google/protobuf/timestamp.proto", "foxglove/Vector3.proto", "foxglove/Quaternion.proto",
                    "foxglove/Pose.proto", "foxglove/PoseInFrame.proto"),
    LOCATION_FIX: ("google/protobuf/timestamp.proto", "foxglove/Color.proto", "foxglove/KeyValuePair.proto",
                   "foxglove/Vector3.proto", "foxglove/LocationFix.proto"),
}  # fmt: skip


def _file(name: str) -> descriptor_pb2.FileDescriptorProto:
    if name == "google/protobuf/timestamp.proto":
        proto = descriptor_pb2.FileDescriptorProto()
        timestamp_pb2.DESCRIPTOR.CopyToProto(proto)
        return proto
    message, deps, extra, fields = _PROTOS[name]
    text = f'name: "{name}" package: "foxglove" syntax: "proto3" {deps} '
    text += f'message_type {{ name: "{message}" {fields} {extra} }}'
    return text_format.Parse(text, descriptor_pb2.FileDescriptorProto())


SCHEMA_DATA = {
    root: descriptor_pb2.FileDescriptorSet(file=[_file(n) for n in files]).SerializeToString()
    for root, files in _ROOTS.items()
}
_pool = descriptor_pool.DescriptorPool()
for _name in dict.fromkeys(n for files in _ROOTS.values() for n in files):
    _pool.Add(_file(_name))
_CLASSES = {root: message_factory.GetMessageClass(_pool.FindMessageTypeByName(root)) for root in _ROOTS}

_LOCATION = struct.Struct("<BdBdBdBB9dBB")  # fields 1-5: lat, lon, alt, the covariance (9 packed doubles), its type
_COVARIANCE_UNKNOWN = (0.0,) * 9
_POSE = struct.Struct("<BBBBBdBdBdBBBdBdBdBd")  # field 3: Pose { position Vector3, orientation Quaternion }


def _varint(n: int) -> bytes:
    """A non-negative integer below 2**35 as a protobuf varint (7 bits a byte, low first), written out."""
    if n < 0x80:
        return bytes((n,))
    if n < 0x4000:
        return bytes((n & 0x7F | 0x80, n >> 7))
    if n < 0x200000:
        return bytes((n & 0x7F | 0x80, n >> 7 & 0x7F | 0x80, n >> 14))
    if n < 0x10000000:
        return bytes((n & 0x7F | 0x80, n >> 7 & 0x7F | 0x80, n >> 14 & 0x7F | 0x80, n >> 21))
    return bytes((n & 0x7F | 0x80, n >> 7 & 0x7F | 0x80, n >> 14 & 0x7F | 0x80, n >> 21 & 0x7F | 0x80, n >> 28))


def timestamp(time_us: int) -> bytes:
    """A google.protobuf.Timestamp's fields (seconds, nanos) for a time in integer microseconds (< 2**35 s)."""
    return b"\x08" + _varint(time_us // 1_000_000) + b"\x10" + _varint((time_us % 1_000_000) * 1000)


def _string(key: int, text: bytes) -> bytes:
    return bytes((key, len(text))) + text  # frame ids are short: a one-byte length


def encode_location(stamp: bytes, frame_id: bytes, lat_deg: float, lon_deg: float, alt_m: float) -> bytes:
    """A foxglove.LocationFix: degrees, metres above mean sea level; covariance unknown. stamp: timestamp()."""
    head = _LOCATION.pack(0x09, lat_deg, 0x11, lon_deg, 0x19, alt_m, 0x22, 72, *_COVARIANCE_UNKNOWN, 0x28, 0)
    return b"".join((head, b"\x32", bytes((len(stamp),)), stamp, _string(0x3A, frame_id)))


def encode_pose(stamp: bytes, frame_id: bytes, position, orientation) -> bytes:
    """A foxglove.PoseInFrame: position (m) and orientation (quaternion x, y, z, w) in frame_id. stamp: timestamp()."""
    x, y, z = position
    qx, qy, qz, qw = orientation
    pose = _POSE.pack(0x1A, 67, 0x0A, 27, 0x09, x, 0x11, y, 0x19, z, 0x12, 36, 0x09, qx, 0x11, qy, 0x19, qz, 0x21, qw)
    return b"".join((b"\x0a", bytes((len(stamp),)), stamp, _string(0x12, frame_id), pose))


def decode(schema: str, data: bytes) -> dict:
    """A LocationFix or PoseInFrame as the dict its JSON record was ({sec, nsec} times)."""
    m = _CLASSES[schema].FromString(data)
    stamp = {"sec": m.timestamp.seconds, "nsec": m.timestamp.nanos}
    if schema == LOCATION_FIX:
        return {"timestamp": stamp, "frame_id": m.frame_id, "latitude": m.latitude, "longitude": m.longitude,
                "altitude": m.altitude, "position_covariance": list(m.position_covariance),
                "position_covariance_type": m.position_covariance_type}  # fmt: skip
    p, q = m.pose.position, m.pose.orientation
    pose = {"position": {"x": p.x, "y": p.y, "z": p.z}, "orientation": {"x": q.x, "y": q.y, "z": q.z, "w": q.w}}
    return {"timestamp": stamp, "frame_id": m.frame_id, "pose": pose}
