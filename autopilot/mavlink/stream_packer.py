"""The high-rate telemetry streams, scheduled, built and framed in compiled code from one snapshot of the vehicle.

    snap = np.zeros(SNAPSHOT_SLOTS + MAX_VALUES)  # the vehicle, filled by TelemetryService once a tick
    earliest, geo, trajectory, outputs = stream_due(snap, now_us, schedule, io, out, sysid, compid, LAYOUT,
                                                    *float_bits())

At PX4's default rates a vehicle sends about 760 frames a second on its two links, 80 % of them the dozen
messages built here; building each in Python (the builder, pymavlink's x_encode, the frame's header and
CRC) was most of a fleet vehicle-tick's growth over the rates of before. Here one compiled call a tick
does it for every link: for each link's streams (its rows of `schedule`: the kinds, intervals and next due
times of its streams, in the link's order), it moves each stream that is due to its next time, builds the
message of a compiled kind from the snapshot into the link's row of `out`, framed as pymavlink frames it
(frames.py has the layout, the MAVLink spec's "Packet Serialization"), and lists the streams whose messages
Python builds (HEARTBEAT, SYS_STATUS, HIGHRES_IMU and the rest, each rare or stateful) in the link's fourth
row, in order. A link's row of `io` holds, after the call, its frames' bytes, the frames, the Python streams
due and its sequence number after its frames (the number of its first frame before the call). The snapshot's
slots after SNAPSHOT_SLOTS are a message's values while it is built.

A message's fields are written in wire order from its values in the order of pymavlink's x_encode
arguments (an array element by element), at the offsets and types LAYOUT takes from pymavlink's own
message classes; integer fields take values already rounded (`rounded`: Python's round, half to even),
and a value that is not finite is written 0 in an integer field (Python's round would raise). The
payload loses its trailing zero bytes (at least one is kept), as in MAVLink 2. NUMBA_DISABLE_JIT=1 runs it
all as Python, giving the same frames (the tests compare them).
"""

from __future__ import annotations

import inspect
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.jit import jit, jittable
from mavfleet.autopilot.mathutil import clamp, rotate_inv

M = mavlink

# -- the snapshot: what the compiled messages are built from (TelemetryService._snapshot fills it) ------------
T_US = 0  # the vehicle's time (us since boot)
EST = 1  # 1.0: an estimate exists
POS_VALID = 2  # 1.0: its position is valid
EST_T_US = 3  # the estimate's time (us)
POS = 4  # position NED (m), 3 slots
VEL = 7  # velocity NED (m/s), 3
QUAT = 10  # attitude quaternion w, x, y, z (body FRD to NED), 4
RATES = 14  # body rates FRD (rad/s), 3
EULER = 17  # roll, pitch, yaw (rad), 3
GEO = 20  # 1.0: the estimate's latitude, longitude, altitude are known (the origin is set)
LAT_LON_ALT = 21  # degrees, degrees, m AMSL, 3
HOME_D = 24  # home's down coordinate in the local frame (m)
TRAJECTORY = 25  # 1.0: a trajectory setpoint exists
SP_POS = 26  # its position NED (m; NaN: not controlled), 3
SP_VEL = 29  # velocity (m/s), 3
SP_ACC = 32  # acceleration (m/s^2), 3
SP_YAW = 35  # yaw (rad)
SP_YAWSPEED = 36  # yaw rate (rad/s)
ATTITUDE_SP = 37  # 1.0: an attitude setpoint exists
SP_QUAT = 38  # its quaternion, 4
SP_THRUST = 42  # its collective thrust (normalised, signed)
RATES_SP = 43  # the rate setpoint FRD (rad/s), 3
ARMED = 46  # 1.0: armed
THRUST = 47  # the collective thrust command (0..1)
OUTPUTS = 48  # the number of actuator commands (up to 16)
COMMANDS = 49  # the actuator commands (0..1), 16
SNAPSHOT_SLOTS = 65
# the groups of slots after the estimate's (GEO, TRAJECTORY, ATTITUDE_SP on): TelemetryService fills one only on a tick
# a stream that reads it is due, which stream_due tells for the next tick
GEO_GROUP, TRAJECTORY_GROUP, OUTPUTS_GROUP = 1, 2, 4  # bits

# -- the messages built here, one kind each -------------------------------------------------------------------
COMPILED = (
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "POSITION_TARGET_LOCAL_NED",
    "ATTITUDE_TARGET",
    "SERVO_OUTPUT_RAW",
    "ODOMETRY",
    "ALTITUDE",
    "VFR_HUD",
    "TIMESYNC",
    "SYSTEM_TIME",
)
(ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, POSITION_TARGET_LOCAL_NED, ATTITUDE_TARGET,
 SERVO_OUTPUT_RAW, ODOMETRY, ALTITUDE, VFR_HUD, TIMESYNC, SYSTEM_TIME) = range(len(COMPILED))  # fmt: skip
KINDS = {getattr(M, f"MAVLINK_MSG_ID_{name}"): kind for kind, name in enumerate(COMPILED)}  # msg id -> kind
# the groups each kind's message reads (build), by kind
READS = np.zeros(len(COMPILED), np.int64)
READS[[GLOBAL_POSITION_INT, ALTITUDE]] = GEO_GROUP
READS[VFR_HUD] = GEO_GROUP | OUTPUTS_GROUP  # the throttle
READS[POSITION_TARGET_LOCAL_NED] = TRAJECTORY_GROUP
READS[[ATTITUDE_TARGET, SERVO_OUTPUT_RAW]] = OUTPUTS_GROUP
PYTHON = -1  # the kind of a stream whose message Python builds
OFF = -1  # the interval of a slot that streams nothing
KINDS_ROW, INTERVALS_ROW, DUE_ROW, PYTHON_DUE_ROW = range(4)  # a link's rows of `schedule`
BYTES, FRAMES, WAITING, SEQ = range(4)  # a link's row of `io`

# PX4 SITL's motor outputs (ROMFS/px4fmu_common/init.d-posix/airframes/4001_gz_x500: SIM_GZ_EC_MIN 150,
# SIM_GZ_EC_MAX 1000, disarmed 0), as SERVO_OUTPUT_RAW_0 reports them (streams/SERVO_OUTPUT_RAW.hpp)
OUTPUT_MIN, OUTPUT_MAX, OUTPUT_DISARMED = 150, 1000, 0
MAX_OUTPUTS = 16

# -- the layouts, from pymavlink's message classes ------------------------------------------------------------
# field type -> (code, bytes); no compiled message has a double or a char field
_TYPES = {"uint8_t": (0, 1), "int8_t": (1, 1), "uint16_t": (2, 2), "int16_t": (3, 2), "uint32_t": (4, 4),
          "int32_t": (5, 4), "uint64_t": (6, 8), "int64_t": (7, 8), "float": (8, 4)}  # fmt: skip
U8, I8, U16, I16, U32, I32, U64, I64, F32 = range(9)
HEAD = 4  # a layout row: msg id, CRC_EXTRA, number of values, payload bytes, then (offset, type) per value


def _layout_row(cls: type) -> list[int]:
    """The message's row of LAYOUT: its values in x_encode's order, each with its byte offset in the payload and
    its type code, an array's elements one by one."""
    sizes = dict(zip(cls.fieldnames, (_TYPES[t][1] for t in cls.fieldtypes), strict=True))
    offsets, offset = {}, 0
    for name, length in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        offsets[name] = offset
        offset += sizes[name] * max(1, length)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    cells = []
    for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        code, size = _TYPES[ftype]
        cells += [(offsets[name] + size * k, code) for k in range(max(1, lengths[name]))]
    encode = inspect.signature(getattr(M.MAVLink, f"{cls.msgname.lower()}_encode"))
    assert list(encode.parameters)[1:] == cls.fieldnames, cls.msgname  # the values are x_encode's arguments
    return [cls.id, cls.crc_extra, len(cells), offset] + [x for cell in cells for x in cell]


def _layout() -> np.ndarray:
    rows = [_layout_row(getattr(M, f"MAVLink_{name.lower()}_message")) for name in COMPILED]
    table = np.zeros((len(rows), max(map(len, rows))), np.int64)
    for i, row in enumerate(rows):
        table[i, : len(row)] = row
    return table


LAYOUT = _layout()
MAX_VALUES = int(LAYOUT[:, 2].max())
# a link's row of `out`: every compiled message at once, framed (10 header and 2 CRC bytes each); it is less than
# a datagram (links.MAX_DATAGRAM_BYTES), so that a coalescing link sends it as one
FRAMES_CAPACITY = int(LAYOUT[:, 3].sum()) + 12 * len(COMPILED)


def float_bits() -> tuple[np.ndarray, np.ndarray]:
    """A float32 and the same memory as int32: frame's scratch, which gives a float field its bits."""
    f32 = np.zeros(1, np.float32)
    return f32, f32.view(np.int32)


@jit
def stream_due(snap, now, schedule, io, out, sysid, compid, layout, f32, i32):
    """Every link's streams due at `now` (us) moved on, and their messages built (see the module's doc): the
    earliest time (us) anything is due next, and the earliest a message that reads the snapshot's GEO, TRAJECTORY
    and OUTPUTS groups is (READS)."""
    values = snap[SNAPSHOT_SLOTS:]
    earliest = geo = trajectory = outputs = now + 1_000_000
    for link in range(schedule.shape[0]):
        kinds, intervals = schedule[link, KINDS_ROW], schedule[link, INTERVALS_ROW]
        due, python_due = schedule[link, DUE_ROW], schedule[link, PYTHON_DUE_ROW]
        size = frames = waiting = 0
        seq = io[link, SEQ]
        for k in range(kinds.shape[0]):
            interval = intervals[k]
            if interval < 0:
                continue
            kind, when = kinds[k], due[k]
            if when <= now:
                when = max(when + interval, now)
                due[k] = when
                if kind == PYTHON:
                    python_due[waiting] = k
                    waiting += 1
                elif build(kind, snap, values):
                    size = frame(layout[kind], values, out[link], size, seq, sysid, compid, f32, i32)
                    seq = (seq + 1) & 0xFF
                    frames += 1
            earliest = min(earliest, when)
            reads = READS[kind] if kind != PYTHON else 0
            if reads & GEO_GROUP:
                geo = min(geo, when)
            if reads & TRAJECTORY_GROUP:
                trajectory = min(trajectory, when)
            if reads & OUTPUTS_GROUP:
                outputs = min(outputs, when)
        io[link, BYTES], io[link, FRAMES], io[link, WAITING], io[link, SEQ] = size, frames, waiting, seq
    return earliest, geo, trajectory, outputs


def pack_one(snap: np.ndarray, now: int, kind: int, seq: int, sysid: int, compid: int) -> bytes:
    """The message of `kind` framed alone (a request's), numbered seq; b"" if it has nothing to say: stream_due
    on one stream due now, so that one compiled function builds every frame."""
    schedule = np.zeros((1, 4, 1), np.int64)
    schedule[0, :3, 0] = kind, 1, now  # the kind, an interval, due now
    io = np.zeros((1, 4), np.int64)
    io[0, SEQ] = seq
    out = np.zeros((1, FRAMES_CAPACITY), np.uint8)
    stream_due(snap, now, schedule, io, out, sysid, compid, LAYOUT, *float_bits())
    return out[0, : io[0, BYTES]].tobytes()


@jittable
def build(kind, s, v) -> bool:
    """The message of `kind` from the snapshot s, its values in x_encode's order into v; False if it has nothing
    to say yet (no estimate, no valid position, no origin, no setpoint)."""
    boot_ms = s[T_US] // 1000
    has_position = s[EST] != 0.0 and s[POS_VALID] != 0.0
    if kind in (ATTITUDE, ATTITUDE_QUATERNION):
        if s[EST] == 0.0:
            return False
        attitude, n = (EULER, 3) if kind == ATTITUDE else (QUAT, 4)  # roll, pitch, yaw or the quaternion
        v[0] = boot_ms
        for i in range(n):
            v[1 + i] = s[attitude + i]
        for i in range(3):
            v[1 + n + i] = s[RATES + i]
        for i in range(4 * (kind == ATTITUDE_QUATERNION)):  # repr_offset_q
            v[8 + i] = 0.0
    elif kind == LOCAL_POSITION_NED:
        if not has_position:
            return False
        v[0] = boot_ms
        for i in range(3):
            v[1 + i] = s[POS + i]
        for i in range(3):
            v[4 + i] = s[VEL + i]
    elif kind == GLOBAL_POSITION_INT:
        if not has_position or s[GEO] == 0.0:
            return False
        heading = math.degrees(s[EULER + 2]) % 360.0
        v[0] = boot_ms
        v[1] = rounded(s[LAT_LON_ALT] * 1e7)
        v[2] = rounded(s[LAT_LON_ALT + 1] * 1e7)
        v[3] = rounded(s[LAT_LON_ALT + 2] * 1000)
        v[4] = rounded((s[HOME_D] - s[POS + 2]) * 1000)  # relative_alt: above home
        for i in range(3):
            v[5 + i] = rounded(s[VEL + i] * 100)
        v[8] = rounded(heading * 100) % 36000
    elif kind == POSITION_TARGET_LOCAL_NED:
        if s[TRAJECTORY] == 0.0:
            return False
        mask = 0
        for i in range(3):  # type_mask: a NaN component is not controlled (POSITION_TARGET_TYPEMASK)
            bit = 1 << i
            mask |= bit if math.isnan(s[SP_POS + i]) else 0
            mask |= bit << 3 if math.isnan(s[SP_VEL + i]) else 0
            mask |= bit << 6 if math.isnan(s[SP_ACC + i]) else 0
        mask |= 1024 if math.isnan(s[SP_YAW]) else 0
        mask |= 2048 if math.isnan(s[SP_YAWSPEED]) else 0
        v[0] = boot_ms
        v[1] = M.MAV_FRAME_LOCAL_NED
        v[2] = mask
        for i in range(11):  # position, velocity, acceleration, yaw, yaw rate
            v[3 + i] = s[SP_POS + i]
    elif kind == ATTITUDE_TARGET:
        # as PX4's ATTITUDE_TARGET stream (streams/ATTITUDE_TARGET.hpp): the attitude setpoint's quaternion, the
        # rate setpoint and the thrust's length; nothing before the first attitude setpoint
        if s[ATTITUDE_SP] == 0.0:
            return False
        v[0] = boot_ms
        v[1] = 0
        for i in range(4):
            v[2 + i] = s[SP_QUAT + i]
        for i in range(3):
            v[6 + i] = s[RATES_SP + i]
        v[9] = abs(s[SP_THRUST])
    elif kind == SERVO_OUTPUT_RAW:
        v[0] = s[T_US] % 2**32
        v[1] = 0  # port
        n = int(s[OUTPUTS])
        span = OUTPUT_MAX - OUTPUT_MIN
        for i in range(MAX_OUTPUTS):
            if i >= n:
                v[2 + i] = 0
            elif s[ARMED] != 0.0:
                v[2 + i] = int(OUTPUT_MIN + span * clamp(s[COMMANDS + i], 0.0, 1.0) + 0.5)
            else:
                v[2 + i] = OUTPUT_DISARMED
    elif kind == ODOMETRY:
        # as PX4's ODOMETRY stream (streams/ODOMETRY.hpp): the estimate in MAV_FRAME_LOCAL_NED, its velocity rotated
        # into the body frame FRD; the covariances unknown (NaN first, as the message defines)
        if not has_position:
            return False
        q = (s[QUAT], s[QUAT + 1], s[QUAT + 2], s[QUAT + 3])
        vx, vy, vz = rotate_inv(q, (s[VEL], s[VEL + 1], s[VEL + 2]))
        v[0] = s[EST_T_US]
        v[1] = M.MAV_FRAME_LOCAL_NED
        v[2] = M.MAV_FRAME_BODY_FRD
        for i in range(3):
            v[3 + i] = s[POS + i]
        for i in range(4):
            v[6 + i] = s[QUAT + i]
        v[10], v[11], v[12] = vx, vy, vz
        for i in range(3):
            v[13 + i] = s[RATES + i]
        for i in range(42):
            v[16 + i] = 0.0
        v[16] = v[37] = math.nan  # pose_covariance and velocity_covariance: unknown
        v[58] = 0  # reset_counter
        v[59] = M.MAV_ESTIMATOR_TYPE_AUTOPILOT
        v[60] = 0  # quality
    elif kind == ALTITUDE:
        if not has_position or s[GEO] == 0.0:
            return False
        amsl = s[LAT_LON_ALT + 2]
        z = s[POS + 2]
        v[0] = s[T_US]
        v[1] = v[2] = amsl  # altitude_monotonic, altitude_amsl
        v[3] = -z  # altitude_local
        v[4] = s[HOME_D] - z  # altitude_relative
        v[5] = v[6] = math.nan  # altitude_terrain, bottom_clearance: no terrain
    elif kind == VFR_HUD:
        if not has_position or s[GEO] == 0.0:
            return False
        speed = math.hypot(s[VEL], s[VEL + 1])
        v[0] = v[1] = speed  # airspeed: no wind estimate, the ground speed
        v[2] = rounded(math.degrees(s[EULER + 2]) % 360.0) % 360
        v[3] = rounded(s[THRUST] * 100)
        v[4] = s[LAT_LON_ALT + 2]
        v[5] = -s[VEL + 2]
    elif kind == TIMESYNC:
        # PX4's TIMESYNC stream (streams/TIMESYNC.hpp): a request, tc1 0 and ts1 our clock (ns)
        v[0] = 0
        v[1] = s[T_US] * 1000
    elif kind == SYSTEM_TIME:
        # no wall clock on simulated vehicles: Unix time unknown (0), boot time is simulation time
        v[0] = 0
        v[1] = boot_ms
    else:
        return False
    return True


@jittable
def rounded(x: float) -> float:
    """x rounded as Python's round rounds it (half to even), a value that is not finite as it is (frame writes it
    0 in an integer field, where round would raise)."""
    return float(round(x)) if math.isfinite(x) else x


@jittable
def frame(row, values, out, at, seq, sysid, compid, f32, i32):
    """The message of layout `row` and `values` framed at out[at:]: the end of the frame. Each value is written
    little-endian as its field's type, a float's as the bits f32[0] has as i32[0] (the same memory: float_bits),
    here in the loop rather than in a function a field (whose every call would count the arrays' references).
    An array made and viewed here instead costs most of the module's compile on a cold cache."""
    payload = at + 10
    size = row[3]
    for i in range(payload, payload + size):
        out[i] = 0
    for i in range(row[2]):
        code, value = row[HEAD + 2 * i + 1], values[i]
        if code == F32:
            f32[0] = value
            n = np.int64(i32[0])
            width = 4
        else:
            n = int(value) if math.isfinite(value) else 0
            width = 1 << (code >> 1)  # the codes go unsigned, signed, by width: 1, 2, 4, 8 bytes
        field = payload + row[HEAD + 2 * i]
        for b in range(width):
            out[field + b] = (n >> (8 * b)) & 0xFF
    length = size
    while length > 1 and out[payload + length - 1] == 0:
        length -= 1
    msg_id = row[0]
    out[at] = 0xFD
    out[at + 1] = length
    out[at + 2] = 0  # incompat_flags: unsigned
    out[at + 3] = 0  # compat_flags
    out[at + 4] = seq
    out[at + 5] = sysid
    out[at + 6] = compid
    out[at + 7] = msg_id & 0xFF
    out[at + 8] = (msg_id >> 8) & 0xFF
    out[at + 9] = msg_id >> 16
    end = payload + length
    crc = 0xFFFF  # CRC-16/MCRF4XX (X.25) over all but the magic, then CRC_EXTRA, as MAVLink's checksum.h
    for i in range(at + 1, end + 1):
        byte = int(out[i]) if i < end else row[1]
        tmp = (byte ^ crc) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    out[end] = crc & 0xFF
    out[end + 1] = crc >> 8
    return end + 2
