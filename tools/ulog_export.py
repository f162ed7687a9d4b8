"""`mavfleet logs export RUN.mcap --ulog DIR`: one PX4 ULog per vehicle, for PX4 Flight Review, pyulog and PlotJuggler.

Topics, fields and units are PX4's (its msg/*.msg files of v1.15: VehicleLocalPosition, VehicleAttitude,
VehicleAngularVelocity, VehicleGlobalPosition, VehicleStatus, VehicleLandDetected, TrajectorySetpoint,
VehicleAttitudeSetpoint, VehicleRatesSetpoint, ActuatorMotors, SensorCombined, SensorGps, BatteryStatus), each with
the fields our recording has and under PX4's names; what comes from where:

- the ground truth as PX4 SITL logs it: `vehicle_local_position_groundtruth`, `vehicle_attitude_groundtruth`,
  `vehicle_global_position_groundtruth` from the state record (control rate), with `actuator_motors` (the rotor
  commands), `vehicle_status` (arming_state, nav_state from the mode, on each change), `vehicle_attitude_setpoint`
  and `vehicle_rates_setpoint` (the state's setpoints);
- the vehicle's own estimate and sensors from the MAVLink frames it sent (its API link's, else its GCS link's), at
  their stream rates thinned to the logger's intervals: `vehicle_local_position` (LOCAL_POSITION_NED, heading from
  ATTITUDE, the reference from GPS_GLOBAL_ORIGIN), `vehicle_attitude` (ATTITUDE_QUATERNION),
  `vehicle_angular_velocity` (its rates), `vehicle_global_position` (GLOBAL_POSITION_INT), `sensor_combined`
  (HIGHRES_IMU), `vehicle_gps_position` (GPS_RAW_INT), `battery_status` (SYS_STATUS), `vehicle_land_detected`
  (EXTENDED_SYS_STATE, on change), `trajectory_setpoint` and `vehicle_local_position_setpoint`
  (POSITION_TARGET_LOCAL_NED);
- the logged messages from the vehicle's events (its STATUSTEXTs and the simulator's), levels as PX4's (0 emergency
  .. 7 debug);
- the parameters: the airframe's as the vehicle booted with them (the run's `airframe`), then each PARAM_VALUE the
  vehicle sent that changed one, at its time.

A field we do not record is NaN (a float), or left out of the topic's format (an integer), rather than made up.
A vehicle flown by another controller (a simulator port) has no estimate of ours: its file holds the truth and the
motors, and the info message `mavfleet_missing` (and the command's line) names the topics it lacks.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.arming_report import NAV_STATE
from mavfleet.autopilot.mathutil import quat_from_euler
from mavfleet.autopilot.modes import FlightMode
from mavfleet.autopilot.params import ParameterStore
from mavfleet.logs.export import ExportError, atomic_output
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.reader import LogReader
from mavfleet.logs.state_codec import decode_state
from mavfleet.logs.ulog import UlogWriter
from mavfleet.sitl.airframe import autopilot_defaults

NAN = math.nan
F, D, Q, B, U8, U16 = "float", "double", "uint64_t", "bool", "uint8_t", "uint16_t"
T = ("uint64_t", "timestamp")
LOCAL_POSITION = [T, (Q, "timestamp_sample"), (B, "xy_valid"), (B, "z_valid"), (B, "v_xy_valid"), (B, "v_z_valid"),
                  (F, "x"), (F, "y"), (F, "z"), (F, "vx"), (F, "vy"), (F, "vz"), (F, "heading"),
                  (B, "xy_global"), (B, "z_global"), (D, "ref_lat"), (D, "ref_lon"), (F, "ref_alt")]  # fmt: skip
ATTITUDE = [T, (Q, "timestamp_sample"), ("float[4]", "q")]
GLOBAL_POSITION = [T, (Q, "timestamp_sample"), (D, "lat"), (D, "lon"), (F, "alt")]
FORMATS = {
    "vehicle_local_position_groundtruth": LOCAL_POSITION,
    "vehicle_attitude_groundtruth": ATTITUDE,
    "vehicle_global_position_groundtruth": GLOBAL_POSITION,
    "actuator_motors": [T, (Q, "timestamp_sample"), (U16, "reversible_flags"), ("float[12]", "control")],
    "vehicle_status": [T, (U8, "arming_state"), (U8, "nav_state"), (U8, "vehicle_type"), (U8, "system_id")],
    "vehicle_attitude_setpoint": [
        T,
        (F, "roll_body"),
        (F, "pitch_body"),
        (F, "yaw_body"),
        ("float[4]", "q_d"),
        ("float[3]", "thrust_body"),
    ],  # fmt: skip
    "vehicle_rates_setpoint": [T, (F, "roll"), (F, "pitch"), (F, "yaw"), ("float[3]", "thrust_body")],
    "vehicle_local_position": LOCAL_POSITION,
    "vehicle_attitude": ATTITUDE,
    "vehicle_angular_velocity": [T, (Q, "timestamp_sample"), ("float[3]", "xyz")],
    "vehicle_global_position": GLOBAL_POSITION,
    "sensor_combined": [T, ("float[3]", "gyro_rad"), ("float[3]", "accelerometer_m_s2")],
    "vehicle_gps_position": [
        T,
        (D, "latitude_deg"),
        (D, "longitude_deg"),
        (D, "altitude_msl_m"),
        (U8, "fix_type"),
        (F, "eph"),
        (F, "epv"),
        (F, "vel_m_s"),
        (F, "cog_rad"),
        (U8, "satellites_used"),
    ],  # fmt: skip
    "battery_status": [T, (B, "connected"), (F, "voltage_v"), (F, "current_a"), (F, "remaining")],
    "vehicle_land_detected": [T, (B, "landed"), (B, "maybe_landed"), (B, "ground_contact")],
    "trajectory_setpoint": [
        T,
        ("float[3]", "position"),
        ("float[3]", "velocity"),
        ("float[3]", "acceleration"),
        (F, "yaw"),
        (F, "yawspeed"),
    ],  # fmt: skip
    "vehicle_local_position_setpoint": [
        T,
        (F, "x"),
        (F, "y"),
        (F, "z"),
        (F, "vx"),
        (F, "vy"),
        (F, "vz"),
        ("float[3]", "acceleration"),
        (F, "yaw"),
        (F, "yawspeed"),
    ],  # fmt: skip
}
# each topic's logging interval (us; 0: every sample) as PX4 SITL's logger writes it (src/modules/logger/
# logged_topics.cpp, add_default_topics and its CONFIG_ARCH_BOARD_PX4_SITL overrides)
INTERVAL_US = {
    "vehicle_local_position_groundtruth": 20_000, "vehicle_attitude_groundtruth": 10_000,
    "vehicle_global_position_groundtruth": 100_000, "actuator_motors": 100_000, "vehicle_status": 0,
    "vehicle_attitude_setpoint": 50_000, "vehicle_rates_setpoint": 20_000, "vehicle_local_position": 0,
    "vehicle_attitude": 0, "vehicle_angular_velocity": 10_000, "vehicle_global_position": 0, "sensor_combined": 0,
    "vehicle_gps_position": 100_000, "battery_status": 200_000, "vehicle_land_detected": 0,
    "trajectory_setpoint": 200_000, "vehicle_local_position_setpoint": 100_000,
}  # fmt: skip
TRUTH_TOPICS = ("vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth",
                "vehicle_global_position_groundtruth", "actuator_motors", "vehicle_attitude_setpoint",
                "vehicle_rates_setpoint")  # fmt: skip
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2  # VehicleStatus.msg
VEHICLE_TYPE_ROTARY_WING = 1
NAV_STATE_BY_LABEL = {mode.label: NAV_STATE[mode] for mode in FlightMode}
LOG_LEVEL = {5: 0, 4: 3, 3: 4, 2: 6, 1: 7}  # foxglove.Log level (FATAL..DEBUG) to the ULog level (0..7)
PARAMETERS_NOTE = "the airframe's parameters as the vehicle booted, then the changes it sent (PARAM_VALUE)"


@dataclass
class VehicleUlog:
    """One vehicle's topics, in time order per topic: (timestamp us, values)."""

    sysid: int
    rows: dict[str, list[tuple]] = field(default_factory=lambda: defaultdict(list))
    texts: list[tuple[int, int, str]] = field(default_factory=list)  # (us, ULog level, text)
    param_changes: list[tuple[int, str, float]] = field(default_factory=list)
    last_us: dict[str, int] = field(default_factory=dict)  # each topic's last logged sample

    def due(self, name: str, t_us: int) -> bool:
        """The topic's sample at t_us is logged: its logger interval has passed since the last (INTERVAL_US)."""
        last = self.last_us.get(name)
        if last is not None and t_us - last < INTERVAL_US[name]:
            return False
        self.last_us[name] = t_us
        return True

    def append(self, name: str, row: tuple) -> None:
        if self.due(name, row[0]):
            self.rows[name].append(row)

    @property
    def missing(self) -> list[str]:
        return [name for name in FORMATS if not self.rows.get(name)]


def write_ulogs(mcap: str | Path, out_dir: str | Path, sysids: set[int] | None = None) -> list[tuple[Path, list[str]]]:
    """One .ulg per vehicle (or those of `sysids`) in out_dir (created): the files and the topics each lacks. Nothing
    is half-written: each file appears whole or not at all."""
    path = Path(mcap)
    if not path.is_file():
        raise ExportError(f"{path}: no such log")
    reader = LogReader(path)
    meta = reader.read_metadata().get("mavfleet", {})
    vehicles = read_vehicles(reader)
    if not vehicles:
        raise ExportError(f"{path}: no vehicle state in this log (a ULog needs /vehicleN/state)")
    if sysids:
        unknown = sorted(set(sysids) - set(vehicles))
        if unknown:
            raise ExportError(f"--vehicles {unknown[0]}: not in {path} (its vehicles: {sorted(vehicles)})")
        vehicles = {s: v for s, v in vehicles.items() if s in sysids}
    airframe = meta.get("airframe", "quad_x")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for sysid in sorted(vehicles):
        v = vehicles[sysid]
        target = out / f"vehicle{sysid}.ulg"
        with atomic_output(target) as f:
            _write(f, v, airframe, meta)
        written.append((target, v.missing))
    return written


def read_vehicles(reader: LogReader) -> dict[int, VehicleUlog]:
    """Every vehicle's topics from one pass over the log (its state, events and sent frames only: the reader skips
    the other channels' records undecoded)."""
    vehicles: dict[int, VehicleUlog] = {}
    kinds: dict[str, tuple[int, str, str] | None] = {}  # topic -> (sysid, kind, link)
    frames: dict[int, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    next_truth: dict[int, int] = defaultdict(int)  # a vehicle's next state record that some topic may take

    def wanted(topic: str) -> bool:
        if topic not in kinds:
            kinds[topic] = _topic_kind(topic)
        return kinds[topic] is not None

    for m in reader.messages(wanted):
        sysid, kind, link = kinds[m.topic]
        v = vehicles.get(sysid) or vehicles.setdefault(sysid, VehicleUlog(sysid))
        t_us = m.log_time_ns // 1000
        if kind == "state":
            if t_us < next_truth[sysid]:
                continue  # no topic takes this record (the next is due then): left undecoded
            due = [name for name in TRUTH_TOPICS if v.due(name, t_us)]
            next_truth[sysid] = min(v.last_us[name] + INTERVAL_US[name] for name in TRUTH_TOPICS)
            _truth(v, t_us, decode_state(m.data), due)
        elif kind == "events":
            event = m.decode()
            v.texts.append((t_us, LOG_LEVEL.get(event.get("level", 2), 6), event.get("message", "")))
        else:
            frames[sysid][link].append((t_us, m.data))
    for sysid, by_link in frames.items():
        link = "api" if "api" in by_link else sorted(by_link)[0]  # the API link streams the most
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        _telemetry(vehicles[sysid], by_link[link], parser)
    return {s: v for s, v in vehicles.items() if v.rows.get("vehicle_local_position_groundtruth")}


def _topic_kind(topic: str) -> tuple[int, str, str] | None:
    """(sysid, "state" | "events" | "frames", link) of a channel the export reads, None for the rest."""
    parts = topic.split("/")
    if len(parts) < 3 or not parts[1].startswith("vehicle") or not parts[1][7:].isdigit():
        return None
    sysid = int(parts[1][7:])
    if parts[2] in ("state", "events") and len(parts) == 3:
        return sysid, parts[2], ""
    if parts[2] == "mavlink" and len(parts) == 5 and parts[4] == "out":
        return sysid, "frames", parts[3]
    return None


def _truth(v: VehicleUlog, t: int, s: dict, due: list[str]) -> None:
    """The state record's topics: those of `due` (their interval has passed), and vehicle_status on a change (seen
    at the finest of those intervals, 10 ms)."""
    rows = v.rows
    nav_state = NAV_STATE_BY_LABEL.get(s["mode"])  # None: not one of PX4's (a simulator port's vehicle)
    status = (ARMING_STATE_ARMED if s["armed"] else ARMING_STATE_DISARMED, nav_state, VEHICLE_TYPE_ROTARY_WING, v.sysid)
    if nav_state is not None and (not rows["vehicle_status"] or rows["vehicle_status"][-1][1:] != status):
        rows["vehicle_status"].append((t, *status))
    roll, pitch, yaw = s["euler_rad"]
    for name in due:
        if name == "vehicle_local_position_groundtruth":
            n, e, d = s["position_ned_m"]
            vn, ve, vd = s["velocity_ned_m_s"]
            rows[name].append((t, t, True, True, True, True, n, e, d, vn, ve, vd, yaw, False, False, NAN, NAN, NAN))
        elif name == "vehicle_attitude_groundtruth":
            rows[name].append((t, t, *quat_from_euler(roll, pitch, yaw)))
        elif name == "vehicle_global_position_groundtruth":
            rows[name].append((t, t, s["lat_deg"], s["lon_deg"], s["alt_m"]))
        elif name == "actuator_motors":
            commands = list(s["rotor_commands"])[:12]
            rows[name].append((t, t, 0, *commands, *([NAN] * (12 - len(commands)))))
        elif name == "vehicle_attitude_setpoint":
            att = _or_nan(s.get("euler_sp_rad"), 3)
            if any(math.isfinite(a) for a in att):
                q = quat_from_euler(*att) if all(map(math.isfinite, att)) else (NAN,) * 4
                rows[name].append((t, *att, *q, NAN, NAN, NAN))
        elif name == "vehicle_rates_setpoint":
            rates = _or_nan(s.get("rates_sp_frd_rad_s"), 3)
            if any(math.isfinite(r) for r in rates):
                rows[name].append((t, *rates, NAN, NAN, NAN))


def _or_nan(values, n: int) -> tuple[float, ...]:
    """A setpoint of the state record: its n values, None (a free axis) and a missing setpoint as NaN."""
    if not values:
        return (NAN,) * n
    return tuple(NAN if x is None else x for x in values)


def _telemetry(v: VehicleUlog, frames: list[tuple[int, bytes]], parser: M.MAVLink) -> None:
    rows = v.rows
    origin = (False, NAN, NAN, NAN)
    heading = NAN
    landed = None
    for t, data in frames:
        try:
            messages = parse_buffer(data, parser)
        except Exception:  # noqa: BLE001 - a damaged frame in a cut log: skipped
            continue
        for m in messages:
            kind = m.get_msgId()
            if kind == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                tb = m.time_boot_ms * 1000
                v.append("vehicle_local_position", (t, tb, True, True, True, True, m.x, m.y, m.z, m.vx, m.vy, m.vz,
                                                       heading, origin[0], origin[0], *origin[1:]))  # fmt: skip
            elif kind == M.MAVLINK_MSG_ID_ATTITUDE:
                heading = m.yaw
            elif kind == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                tb = m.time_boot_ms * 1000
                v.append("vehicle_attitude", (t, tb, m.q1, m.q2, m.q3, m.q4))
                v.append("vehicle_angular_velocity", (t, tb, m.rollspeed, m.pitchspeed, m.yawspeed))
            elif kind == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
                origin = (True, m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
            elif kind == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                v.append("vehicle_global_position", (t, m.time_boot_ms * 1000, m.lat * 1e-7, m.lon * 1e-7,
                                                        m.alt * 1e-3))  # fmt: skip
            elif kind == M.MAVLINK_MSG_ID_HIGHRES_IMU:
                v.append("sensor_combined", (t, m.xgyro, m.ygyro, m.zgyro, m.xacc, m.yacc, m.zacc))
            elif kind == M.MAVLINK_MSG_ID_GPS_RAW_INT:
                cog = math.radians(m.cog / 100) if m.cog != 65535 else NAN
                eph = m.h_acc * 1e-3 if getattr(m, "h_acc", 0) else NAN
                epv = m.v_acc * 1e-3 if getattr(m, "v_acc", 0) else NAN
                v.append("vehicle_gps_position", (t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.fix_type, eph, epv,
                                                     m.vel / 100 if m.vel != 65535 else NAN, cog,
                                                     m.satellites_visible))  # fmt: skip
            elif kind == M.MAVLINK_MSG_ID_SYS_STATUS:
                current = m.current_battery / 100 if m.current_battery >= 0 else NAN
                remaining = m.battery_remaining / 100 if m.battery_remaining >= 0 else NAN
                v.append("battery_status", (t, m.voltage_battery != 65535, m.voltage_battery / 1000, current,
                                               remaining))  # fmt: skip
            elif kind == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
                now = m.landed_state == M.MAV_LANDED_STATE_ON_GROUND
                if now != landed:
                    landed = now
                    rows["vehicle_land_detected"].append((t, now, now, now))
            elif kind == M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
                p, vel, acc = (m.x, m.y, m.z), (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz)
                v.append("trajectory_setpoint", (t, *p, *vel, *acc, m.yaw, m.yaw_rate))
                v.append("vehicle_local_position_setpoint", (t, *p, *vel, *acc, m.yaw, m.yaw_rate))
            elif kind == M.MAVLINK_MSG_ID_PARAM_VALUE:
                v.param_changes.append((t, m.param_id, m.param_value))


def _write(f, v: VehicleUlog, airframe: str, meta: dict[str, str]) -> None:
    topics = [name for name in FORMATS if v.rows.get(name)]
    start = min(v.rows[name][0][0] for name in topics)
    w = UlogWriter(f, start_us=start)
    for name in topics:
        w.add_format(name, FORMATS[name])
    w.info("char[]", "sys_name", "PX4")
    w.info("char[]", "ver_hw", "MAVFLEET_SITL")
    w.info("char[]", "ver_sw", f"mavfleet {meta.get('version_mavfleet', '')}".strip())
    w.info("char[]", "sys_os_name", "mavfleet")
    w.info("char[]", "mavfleet_airframe", airframe)
    w.info("char[]", "mavfleet_parameters", PARAMETERS_NOTE)
    if v.missing:
        w.info("char[]", "mavfleet_missing", ", ".join(v.missing))
    store = ParameterStore(None, autopilot_defaults(airframe))
    for p in store:
        w.parameter(p.name, store[p.name], p.is_int)
    w.begin_data()
    for name in topics:
        w.subscribe(name)
    known = {p.name: p for p in store}
    values = store.as_dict()
    for t, kind, item in _merged(v, topics):
        if kind == "D":
            w.data(item[0], item[1])
        elif kind == "L":
            w.log(item[0], t, item[1])
        elif item[0] in known and values.get(item[0]) != item[1]:  # a parameter the vehicle changed
            values[item[0]] = item[1]
            w.parameter(item[0], item[1], known[item[0]].is_int)
    w.sync()


def _merged(v: VehicleUlog, topics: list[str]) -> Iterator[tuple[int, str, tuple]]:
    """Every data, logging and parameter message in time order (stable: a topic's own order kept)."""
    items: list[tuple[int, int, str, tuple]] = []
    for name in topics:
        items += [(row[0], 0, "D", (name, row)) for row in v.rows[name]]
    items += [(t, 1, "L", (level, text)) for t, level, text in v.texts]
    items += [(t, 2, "P", (name, value)) for t, name, value in v.param_changes]
    items.sort(key=lambda x: (x[0], x[1]))
    for t, _, kind, item in items:
        yield t, kind, item
