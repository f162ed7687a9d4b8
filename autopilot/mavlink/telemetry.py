"""Telemetry: messages built from the vehicle's state, streamed per link at PX4's default rates for the link's mode.

Every builder takes the service context (for the vehicle view, time and counters) and returns
a message, or None when it has nothing to say yet (no GPS fix, no origin). The high-rate messages
(ATTITUDE, GLOBAL_POSITION_INT and ten more) are built in compiled code instead (stream_packer), from a
snapshot of the vehicle the service takes. TelemetryService streams them per link on simulation time,
each link the set of its mode (stream_sets, `Link.streams`); SET_MESSAGE_INTERVAL changes a link's rates.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.hal import pressure_altitude_m
from mavfleet.autopilot.jit import direct
from mavfleet.autopilot.mathutil import GRAVITY, quat_from_euler
from mavfleet.autopilot.mavlink import dialect, px4
from mavfleet.autopilot.mavlink import stream_packer as packer
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.events_metadata import GENERAL_PATH, METADATA_FILES, mftp_uri
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.mavlink.stream_sets import StreamMode, default_rates
from mavfleet.autopilot.modes import FlightMode

M = mavlink
Builder = Callable[[ServiceContext], "mavlink.MAVLink_message | None"]
STREAM_PHASE_STEP_US = 37_000
UINT16_MAX = 65535

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
)
CONTROLS = (
    M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
# RC_RECEIVER: present and enabled, healthy only while manual control comes in (PX4's HealthFlags without RC)
PRESENT = (SENSORS | CONTROLS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
           | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER)  # fmt: skip


def heartbeat(ctx: ServiceContext):
    v = ctx.vehicle
    armed = v.armed
    status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
    if armed and v.in_failsafe:
        status = M.MAV_STATE_CRITICAL  # as PX4 in failsafe
    return ctx.msg.heartbeat_encode(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, px4.base_mode(v.mode, armed), v.mode.custom_mode, status
    )


def sys_status(ctx: ServiceContext):
    ap = ctx.vehicle
    est = ap.estimate
    health = CONTROLS | M.MAV_SYS_STATUS_SENSOR_BATTERY
    if est is not None and est.attitude_valid:
        health |= SENSORS & ~M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS
    if est is not None and est.position_valid and ap.last_gps is not None:
        health |= M.MAV_SYS_STATUS_SENSOR_GPS
    if ap.preflight_ok:
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
    if ap.manual_control_ok:
        health |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    enabled = (SENSORS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
               | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER)  # fmt: skip
    if ap.armed:
        enabled |= CONTROLS
    bat = ap.last_battery
    s = ctx.stats
    drop_rate = round(10000 * s.dropped / max(1, s.frames_in + s.dropped))
    return ctx.msg.sys_status_encode(
        PRESENT,
        enabled,
        health,
        0,
        round(bat.voltage_v * 1000) if bat else UINT16_MAX,
        round(bat.current_a * 100) if bat else -1,
        math.ceil(bat.remaining * 100) if bat else -1,
        min(10000, drop_rate),
        min(UINT16_MAX, s.dropped),
        min(UINT16_MAX, s.refused),  # errors_count1: commands and setpoints refused
        min(UINT16_MAX, s.handler_errors),  # errors_count2: internal errors handling a message
        min(UINT16_MAX, s.bad_signature),  # errors_count3: frames the signing refused
        0,
    )


def extended_sys_state(ctx: ServiceContext):
    ap = ctx.vehicle
    if not ap.armed or ap.landed:
        state = M.MAV_LANDED_STATE_ON_GROUND
    elif ap.mode is FlightMode.AUTO_TAKEOFF:
        state = M.MAV_LANDED_STATE_TAKEOFF
    elif ap.landing:
        state = M.MAV_LANDED_STATE_LANDING
    else:
        state = M.MAV_LANDED_STATE_IN_AIR
    return ctx.msg.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, state)


GPS_STALE_US = 2_000_000


def gps_raw_int(ctx: ServiceContext):
    """As PX4's GPS_RAW_INT stream (src/modules/mavlink/streams/GPS_RAW_INT.hpp): eph/epv are HDOP/VDOP
    x 100; the accuracies in metres go in the MAVLink 2 extensions h_acc, v_acc, vel_acc (mm, mm/s)."""
    gps = ctx.vehicle.last_gps
    if gps is None or ctx.time_us - gps.time_us > GPS_STALE_US:  # none yet, or the receiver went quiet
        return ctx.msg.gps_raw_int_encode(
            ctx.time_us, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT16_MAX, 0
        )
    vn, ve, _ = gps.vel_ned_m_s
    return ctx.msg.gps_raw_int_encode(
        gps.time_us,
        gps.fix_type,
        round(gps.lat_deg * 1e7),
        round(gps.lon_deg * 1e7),
        round(gps.alt_m * 1000),
        round(gps.hdop * 100),
        round(gps.vdop * 100),
        round(math.hypot(vn, ve) * 100),
        round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) % 36000,
        gps.satellites,
        round(gps.alt_m * 1000),  # alt_ellipsoid: the simulated world has no geoid separation
        round(gps.eph_m * 1000),
        round(gps.epv_m * 1000),
        round(gps.speed_accuracy_m_s * 1000),
        0,
    )


def gps_global_origin(ctx: ServiceContext):
    origin = ctx.vehicle.origin
    if origin is None:
        return None
    return ctx.msg.gps_global_origin_encode(
        round(origin.lat_deg * 1e7), round(origin.lon_deg * 1e7), round(origin.alt_m * 1000), ctx.time_us
    )


class GpsGlobalOrigin:
    """PX4's GPS_GLOBAL_ORIGIN stream (streams/GPS_GLOBAL_ORIGIN.hpp): checked at the stream's rate, sent once
    the origin is set and again only when it moves; a request (REQUEST_MESSAGE) sends it at once."""

    def __init__(self) -> None:
        self._sent = None

    def __call__(self, ctx: ServiceContext):
        origin = ctx.vehicle.origin
        if origin is None or origin == self._sent:
            return None
        return self.request(ctx)

    def request(self, ctx: ServiceContext):
        self._sent = ctx.vehicle.origin
        return gps_global_origin(ctx)


def home_position(ctx: ServiceContext):
    frame = ctx.vehicle.frame()
    if frame is None:
        return None
    home = ctx.vehicle.home_local()
    g = frame.to_geodetic(*home)
    return ctx.msg.home_position_encode(
        round(g.lat_deg * 1e7),
        round(g.lon_deg * 1e7),
        round(g.alt_m * 1000),
        *home,
        (1.0, 0.0, 0.0, 0.0),
        0.0,
        0.0,
        0.0,
        ctx.time_us,
    )


def battery_status(ctx: ServiceContext):
    bat = ctx.vehicle.last_battery
    if bat is None:
        return None
    cell_mv = round(bat.voltage_v / bat.cells * 1000)
    voltages = [cell_mv] * min(bat.cells, 10) + [UINT16_MAX] * (10 - min(bat.cells, 10))
    return ctx.msg.battery_status_encode(
        0,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        32767,  # temperature unknown (INT16_MAX)
        voltages,
        round(bat.current_a * 100),
        round(bat.consumed_mah),
        -1,
        math.ceil(bat.remaining * 100),
    )


def estimator_status(ctx: ServiceContext):
    """As PX4's ESTIMATOR_STATUS stream (streams/ESTIMATOR_STATUS.hpp) from what our estimator has: the
    solution flags of its valid attitude, velocity and position, pos_horiz_ratio the last GPS fix's
    innovation over the gate (EKF2's test ratio: > 1 rejected), the accuracies the GPS's eph and epv (m);
    the other ratios 0 (no magnetometer, height or airspeed gate)."""
    v = ctx.vehicle
    est = v.estimate
    if est is None:
        return None
    flags = M.ESTIMATOR_ATTITUDE if est.attitude_valid else 0
    if est.position_valid:
        flags |= ESTIMATOR_POSITION_FLAGS
    gps = v.last_gps
    eph, epv = (gps.eph_m, gps.epv_m) if gps is not None else (0.0, 0.0)
    ratio = v.gps_test_ratio
    if ratio > 1.0:
        flags |= M.ESTIMATOR_GPS_GLITCH
    return ctx.msg.estimator_status_encode(ctx.time_us, flags, 0.0, ratio, 0.0, 0.0, 0.0, 0.0, eph, epv)


ESTIMATOR_POSITION_FLAGS = (
    M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS
    | M.ESTIMATOR_POS_VERT_ABS | M.ESTIMATOR_PRED_POS_HORIZ_REL | M.ESTIMATOR_PRED_POS_HORIZ_ABS
)  # fmt: skip


def scaled_pressure(ctx: ServiceContext):
    """As PX4's SCALED_PRESSURE stream: the barometer (hPa, cdegC); no differential pressure sensor."""
    baro = ctx.vehicle.last_baro
    if baro is None:
        return None
    return ctx.msg.scaled_pressure_encode(ctx.time_boot_ms, baro.pressure_pa / 100.0, 0.0,
                                          round(baro.temperature_c * 100), 0)  # fmt: skip


def vibration(ctx: ServiceContext):
    """As PX4's VIBRATION stream (streams/VIBRATION.hpp): x the gyro coning metric, y the gyro and z the
    accelerometer vibration (autopilot.imu_status); the simulated accelerometer does not clip."""
    s = ctx.vehicle.imu_status
    return ctx.msg.vibration_encode(ctx.time_us, s.coning_rad2, s.gyro_vibration_rad, s.accel_vibration_m_s, 0, 0, 0)


class HighresImu:
    """PX4's HIGHRES_IMU stream (streams/HIGHRES_IMU.hpp): the IMU sample, its gyro less the estimator's bias
    (the estimate's rates), the magnetometer (gauss) and the barometer, abs_pressure in Pa as PX4 fills it;
    fields_updated marks accel and gyro, and the magnetometer and barometer when a new sample came since
    the last message."""

    def __init__(self) -> None:
        self._mag_us = self._baro_us = -1
        self._altitude_m = 0.0  # the pressure altitude of the barometer sample of _baro_us (m)

    def __call__(self, ctx: ServiceContext):
        v = ctx.vehicle
        imu, est = v.last_imu, v.estimate
        if imu is None or est is None:
            return None
        updated = 0b111111
        mag, baro = v.last_mag, v.last_baro
        mx, my, mz = mag.field_gauss if mag is not None else (0.0, 0.0, 0.0)
        if mag is not None and mag.time_us != self._mag_us:
            updated |= 0b111 << 6
            self._mag_us = mag.time_us
        pressure = temperature = altitude = 0.0
        if baro is not None:
            pressure, temperature = baro.pressure_pa, baro.temperature_c
            if baro.time_us != self._baro_us:
                updated |= (1 << 9) | (1 << 11) | (1 << 12)
                self._baro_us = baro.time_us
                self._altitude_m = pressure_altitude_m(pressure)
            altitude = self._altitude_m
        return ctx.msg.highres_imu_encode(
            imu.time_us, *imu.accel_m_s2, *est.rates_frd_rad_s, mx, my, mz, pressure, 0.0, altitude, temperature,
            updated, 0,
        )  # fmt: skip


class PingRequests:
    """PX4's PING stream (streams/PING.hpp): a request to every system (target 0), its seq counting up; the
    answers are PingService's to read."""

    def __init__(self) -> None:
        self._seq = 0

    def __call__(self, ctx: ServiceContext):
        seq, self._seq = self._seq, (self._seq + 1) % 2**32
        return ctx.msg.ping_encode(ctx.time_us, seq, 0, 0)


def hil_state_quaternion(ctx: ServiceContext):
    """Ground truth (simulated vehicles only)."""
    t = ctx.vehicle.truth()
    if t is None:
        return None
    q = quat_from_euler(*t.euler_rad)
    vn, ve, vd = t.velocity_ned_m_s
    ax, ay, az = t.accel_frd_m_s2
    speed_cm = round(math.sqrt(vn * vn + ve * ve + vd * vd) * 100)
    return ctx.msg.hil_state_quaternion_encode(
        t.time_us,
        q,
        *t.rates_frd_rad_s,
        round(t.lat_deg * 1e7),
        round(t.lon_deg * 1e7),
        round(t.alt_m * 1000),
        round(vn * 100),
        round(ve * 100),
        round(vd * 100),
        speed_cm,
        speed_cm,
        round(ax / GRAVITY * 1000),
        round(ay / GRAVITY * 1000),
        round(az / GRAVITY * 1000),
    )


def protocol_version(ctx: ServiceContext):
    """As PX4's Mavlink::send_protocol_version: MAVLink 2 (200), from 1.0 (100) to 2.0; no hashes."""
    return dialect.PROTOCOL_VERSION(200, 100, 200, [0] * 8, [0] * 8)


def component_metadata(ctx: ServiceContext):
    """As PX4's COMPONENT_METADATA stream (streams/COMPONENT_METADATA.hpp): where the general metadata file is
    on the vehicle's FTP server, and its CRC-32."""
    general = METADATA_FILES[GENERAL_PATH]
    return dialect.COMPONENT_METADATA(ctx.time_boot_ms, zlib.crc32(general), mftp_uri(GENERAL_PATH).encode())


CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    | M.MAV_PROTOCOL_CAPABILITY_FTP
)
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reports as PX4 1.15.0 (release)


def autopilot_version(ctx: ServiceContext):
    return ctx.msg.autopilot_version_encode(
        CAPABILITIES,
        FLIGHT_SW_VERSION,
        0,
        0,
        0,
        bytes(8),
        bytes(8),
        bytes(8),
        0,
        0,
        ctx.sysid,  # uid: unique per vehicle in a fleet
    )


BUILDERS: dict[int, Builder] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: scaled_pressure,
    M.MAVLINK_MSG_ID_VIBRATION: vibration,
    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: hil_state_quaternion,
    dialect.PROTOCOL_VERSION.id: protocol_version,
    dialect.COMPONENT_METADATA.id: component_metadata,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}


@dataclass
class _Schedule:
    """One link's streams: msg id -> interval (us; absent: not streamed), in the order the link sends them (its
    defaults', then those added), and when each is next due (us) as of the service's last change of the streams
    (between changes, the link's DUE_ROW of the service's table has it)."""

    link: Link
    encoder: mavlink.MAVLink  # the link's own (its sequence number)
    defaults_us: dict[int, int]  # the link's default streams: msg id -> interval (us)
    intervals_us: dict[int, int]
    next_due_us: dict[int, int]


class TelemetryService:
    """Streams every link's messages when due; answers single requests for any message it can build.

    The messages of stream_packer.COMPILED are built there, in one compiled call a tick for every link, from a
    snapshot of the vehicle (`_snapshot`); the rest by their builders here, after them on the same link.
    `builders` adds to BUILDERS the messages other services own (MISSION_CURRENT). `rates_hz` (msg id -> Hz)
    replaces every link's default set; without it a link streams its own (`Link.streams`), or PX4's normal
    mode's when it has none.
    """

    def __init__(
        self, ctx: ServiceContext, builders: dict[int, Builder], rates_hz: dict[int, float] | None = None
    ) -> None:
        self.ctx = ctx
        stateful = {M.MAVLINK_MSG_ID_HIGHRES_IMU: HighresImu(), M.MAVLINK_MSG_ID_PING: PingRequests(),
                    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: GpsGlobalOrigin()}  # fmt: skip
        self._builders = {**BUILDERS, **stateful, **builders}
        self._streamable = {**dict.fromkeys(self._builders, packer.PYTHON), **packer.KINDS}  # msg id -> kind
        self._rates_hz = rates_hz
        self._schedules: list[_Schedule] = []
        self._next_due_us = 0  # the earliest time anything is due on a link (us): before it, update has nothing to do
        self._groups_due_us = (0, 0, 0)  # the earliest a message reads the GEO, TRAJECTORY, OUTPUTS group (us)
        self._snap = np.zeros(packer.SNAPSHOT_SLOTS + packer.MAX_VALUES)  # and a compiled message's values
        self._snap_bytes = memoryview(self._snap).cast("B")  # the same memory, for struct.pack_into
        self._bits = packer.float_bits()
        self._arrays(0)

    def handlers(self) -> dict[str, Handler]:
        return {}

    def add_link(self, link: Link) -> None:
        rates = self._rates_hz or link.streams or default_rates(StreamMode.NORMAL)
        defaults = {mid: round(1e6 / hz) for mid, hz in rates.items() if mid in self._streamable}
        # each vehicle's streams start at their own phase, so a fleet's 1 Hz messages do not all fall on one tick
        phase = {mid: (self.ctx.sysid * STREAM_PHASE_STEP_US) % interval for mid, interval in defaults.items()}
        self._keep_due()
        self._schedules.append(_Schedule(link, self.ctx.encoder(link), defaults, dict(defaults), phase))
        self._arrays(len(self._schedules))
        self._next_due_us, self._groups_due_us = 0, (0, 0, 0)

    def can_stream(self, msg_id: int) -> bool:
        return msg_id in self._streamable

    def set_interval(self, link: Link, msg_id: int, interval_us: int | None) -> None:
        """Stream msg_id every interval_us on this link; None restores the default, -1 stops it."""
        s = self._schedule(link)
        now = self.ctx.time_us
        self._keep_due()
        if interval_us is None:
            interval_us = s.defaults_us.get(msg_id, -1)
        if interval_us < 0:
            s.intervals_us.pop(msg_id, None)
        elif s.intervals_us.get(msg_id) != interval_us:  # the same interval again changes nothing (nor the phase)
            s.intervals_us[msg_id] = interval_us
            s.next_due_us[msg_id] = now
        self._arrays(len(self._schedules))
        self._next_due_us, self._groups_due_us = now, (now, now, now)

    def interval_us(self, link: Link, msg_id: int) -> int:
        """As MESSAGE_INTERVAL reports it: the interval (us), -1 if not streamed here, 0 if there is no such message."""
        if msg_id not in self._streamable:
            return 0
        return self._schedule(link).intervals_us.get(msg_id, -1)

    def send_once(self, link: Link, msg_id: int) -> bool:
        """Send msg_id now on this link; False if it cannot be built (unknown, or nothing to say yet)."""
        kind = self._streamable.get(msg_id)
        if kind is None:
            return False
        if kind == packer.PYTHON:
            builder = self._builders[msg_id]
            msg = getattr(builder, "request", builder)(self.ctx)
            if msg is not None:
                self.ctx.send(link, msg)
            return msg is not None
        self._snapshot(True, True, True)
        encoder = self.ctx.encoder(link)
        frame = packer.pack_one(self._snap, self.ctx.time_us, kind, encoder.seq, encoder.srcSystem,
                                encoder.srcComponent)  # fmt: skip
        if frame:
            encoder.seq = (encoder.seq + 1) % 256
            self.ctx.send_packed(link, frame, 1)
        return bool(frame)

    def update(self) -> None:
        now = self.ctx.time_us
        if now < self._next_due_us or not self._schedules:  # on most ticks nothing is due on any link
            return
        schedules, io = self._schedules, self._io
        for i, s in enumerate(schedules):
            io[i, packer.SEQ] = s.encoder.seq
        geo, trajectory, outputs = self._groups_due_us
        self._snapshot(now >= geo, now >= trajectory, now >= outputs)
        encoder = schedules[0].encoder
        ids = encoder.srcSystem, encoder.srcComponent
        self._next_due_us, *groups = _stream_due(
            self._snap, now, self._table, io, self._out, *ids, packer.LAYOUT, *self._bits
        )
        self._groups_due_us = tuple(groups)
        built: dict[int, object] = {}  # a message due on several links this tick is built once
        builders, ctx = self._builders, self.ctx
        for s, (size, frames, waiting, seq), row, mids, python_due in zip(
            schedules, io.tolist(), self._rows, self._mids, self._python_due, strict=True
        ):
            s.encoder.seq = seq
            if size:
                ctx.send_packed(s.link, row[:size].tobytes(), frames)
            if waiting:
                out = []
                for k in python_due[:waiting].tolist():
                    msg_id = mids[k]
                    msg = built[msg_id] if msg_id in built else built.setdefault(msg_id, builders[msg_id](ctx))
                    if msg is not None:
                        out.append(msg)
                if out:
                    ctx.send_all(s.link, out)

    def _snapshot(self, geo: bool, trajectory: bool, outputs: bool) -> None:
        """The vehicle into the snapshot the compiled messages are built from (stream_packer's slots): its estimate,
        and each later group of slots only when a message that reads it is due (stream_packer.READS): the latitude,
        longitude and altitude (`geo`: a conversion), the trajectory setpoint, the attitude setpoint and outputs.
        A message that reads only the estimate (ATTITUDE at 100 Hz, LOCAL_POSITION_NED, ODOMETRY) needs none of
        them, and packing them costs twice what the estimate does."""
        v, snap = self.ctx.vehicle, self._snap
        est = v.estimate
        snap[packer.T_US] = self.ctx.time_us
        if est is None:
            snap[packer.EST] = 0.0
        else:
            _ESTIMATE.pack_into(self._snap_bytes, 8 * packer.EST, 1.0, est.position_valid, est.time_us,
                                *est.position_ned_m, *est.velocity_ned_m_s, *est.quaternion, *est.rates_frd_rad_s,
                                *est.euler())  # fmt: skip
        if geo:
            g = v.estimated_geodetic()
            if g is None:
                snap[packer.GEO] = 0.0
            else:
                _GEODETIC.pack_into(self._snap_bytes, 8 * packer.GEO, 1.0, *g, v.home_local()[2])
        if not (trajectory or outputs):
            return
        control = v.control
        if trajectory:
            sp = control.trajectory
            if sp is None:
                snap[packer.TRAJECTORY] = 0.0
            else:
                _TRAJECTORY.pack_into(self._snap_bytes, 8 * packer.TRAJECTORY, 1.0, *sp.position_ned_m,
                                      *sp.velocity_ned_m_s, *sp.acceleration_ned_m_s2, sp.yaw_rad,
                                      sp.yawspeed_rad_s)  # fmt: skip
        if outputs:
            att = control.attitude
            commands = control.commands[: packer.MAX_OUTPUTS]
            _OUTPUTS.pack_into(self._snap_bytes, 8 * packer.ATTITUDE_SP, att is not None,
                               *(att.quaternion if att is not None else _NO_QUATERNION),
                               att.thrust if att is not None else 0.0, *control.rates_sp, v.armed, control.thrust,
                               len(commands), *commands, *_NO_COMMANDS[len(commands) :])  # fmt: skip

    def _keep_due(self) -> None:
        """Each link's streams' next due times from the table into its schedule (before the table is rebuilt)."""
        for s, mids, due in zip(self._schedules, self._mids, self._table[:, packer.DUE_ROW].tolist(), strict=True):
            s.next_due_us = dict(zip(mids, due, strict=False))

    def _arrays(self, links: int) -> None:
        """The compiled scheduler's arrays anew from the schedules, rows per link (stream_packer.stream_due)."""
        self._table = np.zeros((links, 4, len(self._streamable)), np.int64)
        self._table[:, packer.KINDS_ROW] = packer.PYTHON
        self._table[:, packer.INTERVALS_ROW] = packer.OFF
        self._mids: list[list[int]] = []  # each link's streams' msg ids, in the order of its table's columns
        for i, s in enumerate(self._schedules):
            mids = list(s.intervals_us)
            self._mids.append(mids)
            for k, mid in enumerate(mids):
                self._table[i, :3, k] = self._streamable[mid], s.intervals_us[mid], s.next_due_us.get(mid, 0)
        self._python_due = list(self._table[:, packer.PYTHON_DUE_ROW])  # each link's row of them, a view
        self._io = np.zeros((links, 4), np.int64)
        self._out = np.zeros((links, packer.FRAMES_CAPACITY), np.uint8)
        self._rows = [memoryview(row) for row in self._out]  # each link's frames, as bytes are cut from them

    def _schedule(self, link: Link) -> _Schedule:
        for s in self._schedules:
            if s.link is link:
                return s
        raise KeyError(link.name)


_stream_due = direct(packer.stream_due)  # every tick a stream is due: past numba's dispatcher

# the snapshot's groups, packed at their first slot (stream_packer's slot constants say what each holds)
_ESTIMATE = struct.Struct(f"<{packer.GEO - packer.EST}d")
_GEODETIC = struct.Struct(f"<{packer.TRAJECTORY - packer.GEO}d")
_TRAJECTORY = struct.Struct(f"<{packer.ATTITUDE_SP - packer.TRAJECTORY}d")
_OUTPUTS = struct.Struct(f"<{packer.SNAPSHOT_SLOTS - packer.ATTITUDE_SP}d")
_NO_QUATERNION = (1.0, 0.0, 0.0, 0.0)
_NO_COMMANDS = (0.0,) * packer.MAX_OUTPUTS
