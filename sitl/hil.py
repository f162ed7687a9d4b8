"""The gray-box port: a simulated vehicle flown by an external flight controller over PX4's simulator protocol.

Section 3.1 of Benini et al. (2012): the simulator sends the vehicle's state to an external control
system and gets rotor commands back. This is how PX4 SITL meets its simulators (Gazebo, jMAVSim): the
simulator listens on TCP 4560+i, the controller connects, and they trade HIL messages in lockstep.
What is sent and how it is read follows PX4's src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp:

- the simulator waits for the controller's first frame (PX4 sends SET_MESSAGE_INTERVAL first, a
  HEARTBEAT later), then sends HIL_SENSOR at the sensor rate
  (250 Hz; `fields_updated`: accel 0b111, gyro 0b111000, mag 0b111000000 when the magnetometer has a
  new sample, baro 0b1101000000000 when the barometer has; pressure in hPa, field in gauss, id 0),
  HIL_GPS when the receiver delivers a fix (degE7, mm, cm/s, cdeg, eph/epv in cm), HIL_STATE_QUATERNION
  (the ground truth) at the interval the controller asks with MAV_CMD_SET_MESSAGE_INTERVAL (PX4 asks
  for 5000 us), and HEARTBEAT at 1 Hz;
- the controller answers each HIL_SENSOR with HIL_ACTUATOR_CONTROLS: `mode` bit 128 = armed,
  `controls[0..3]` the motor outputs 0..1 in PX4's quad-X order (1 front right, 2 rear left,
  3 front left, 4 rear right: the airframes' rotor-1..4);
- lockstep: the physics steps only once the controls for the last sensor time have come (the
  controller's clock is HIL_SENSOR's time_usec). A controller silent for `controller_timeout_s` of
  wall time once its first controls came is lost (PX4 starts its modules after the TCP connection, so
  the first controls may be late): a STATUSTEXT-worthy event, the motors cut, the physics runs on (the vehicle falls
  and lands: it never hangs the fleet); its next controls resume the lockstep.

**The paper's Table 1 flavour** (`protocol="table1"`, `mavfleet sitl --hil table1`): the same port,
start and lockstep, for a controller of a few lines. Each step the simulator sends DEBUG_FLOAT_ARRAY
named "table1" whose data[0..11] are Table 1's twelve outputs in its order and in SI units: position
x, y, z (m, NED from the vehicle's home), linear speed x, y, z (m/s, NED), pitch, roll, yaw (rad),
the angular speeds about pitch, roll and yaw (rad/s, body FRD: q, p, r). The controller answers
with DEBUG_FLOAT_ARRAY named "table1in", data[0..3] = Table 1's four inputs (rpm): for altitude,
pitch, roll and yaw, which `table1_rotor_rpm` mixes into the rotor speeds (rotor i = altitude
+- pitch +- roll +- yaw, the signs of the quad X; a positive term pitches nose up, rolls right,
yaws right). Any rotor speed above zero arms; all at zero stop.

Bad input is dropped and counted (`HilStats`): frames that do not parse, frames from another system
than the controller's first frame, controls that are NaN or outside [-1, 1].
"""

from __future__ import annotations

import math
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.hal import SensorFrame, pressure_altitude_m
from mavfleet.autopilot.mathutil import GRAVITY, quat_from_euler
from mavfleet.autopilot.mavlink import Link
from mavfleet.autopilot.mavlink.frames import PayloadEncoder, pack_frame
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.sitl.physics_rate import check_physics_rate
from mavfleet.sitl.quadrotor import QuadrotorSim, TruthState
from mavfleet.sitl.records import external_state_fields

HIL_PORT_BASE = 4560
SENSOR_RATE_HZ = 250
ACCEL, GYRO, MAG, BARO = 0b111, 0b111000, 0b111000000, 0b1101000000000
MODE_FLAG_ARMED = 128
HEARTBEAT_PERIOD_US = 1_000_000
CONTROLLER_TIMEOUT_S = 2.0
# Waiting in lockstep for a controller's answer, the link is polled without sleeping for this long after the
# sample goes out (wall s), then select sleeps until something arrives: waking a process that sleeps costs tens
# of microseconds on a virtual machine (an interrupt to another CPU), more than a controller takes to answer.
LOCKSTEP_POLL_S = 0.0002
COMPID_SIMULATOR = 51  # what PX4's Gazebo bridge uses; PX4's simulator_mavlink does not check it


@dataclass(frozen=True, slots=True)
class HilConfig:
    """controller_timeout_s: wall seconds without the controller's answer (HIL_ACTUATOR_CONTROLS while the
    simulator waits for them; ArduPilot's servo packet on the JSON port, sitl.ardupilot_json) after which the
    controller counts as lost and the motors are cut."""

    controller_timeout_s: float = CONTROLLER_TIMEOUT_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.controller_timeout_s) and self.controller_timeout_s > 0):
            raise ValueError(f"controller_timeout_s must be > 0, got {self.controller_timeout_s!r}")


@dataclass
class HilStats:
    frames_in: int = 0
    controls: int = 0  # HIL_ACTUATOR_CONTROLS accepted
    bad_frames: int = 0  # did not parse (CRC, length, garbage)
    foreign: int = 0  # from another system than the controller's
    bad_controls: int = 0  # NaN or outside [-1, 1]: dropped whole
    steps: int = 0  # control periods simulated
    sensors_out: int = 0  # HIL_SENSOR sent
    lost: int = 0  # times the controller was lost
    events: list[tuple[int, int, str]] = field(default_factory=list)  # (time_us, severity, text)


PROTOCOLS = ("px4", "table1")
TABLE1_OUT, TABLE1_IN = b"table1", b"table1in"


def table1_outputs(truth: TruthState) -> list[float]:
    """Table 1's twelve outputs, in its order (SI; NED position and velocity, rad, body rad/s)."""
    roll, pitch, yaw = truth.euler_rad
    p, q, r = truth.rates_frd_rad_s
    return [*truth.position_ned_m, *truth.velocity_ned_m_s, pitch, roll, yaw, q, p, r]


def table1_rotor_rpm(altitude: float, pitch: float, roll: float, yaw: float) -> list[float]:
    """Table 1's four inputs (rpm) as the four rotor speeds (rpm) of the quad X, rotor-1..4: front right
    and rear left turn counter-clockwise (they yaw the vehicle right), front left and rear right clockwise."""
    return [
        altitude + pitch - roll + yaw,  # 1 front right
        altitude - pitch + roll + yaw,  # 2 rear left
        altitude + pitch + roll - yaw,  # 3 front left
        altitude - pitch - roll - yaw,  # 4 rear right
    ]


class HilVehicle:
    """One vehicle's physics and sensors behind PX4's simulator protocol (or Table 1's), on a link (a TCP server)."""

    def __init__(
        self,
        sim: QuadrotorSim,
        sysid: int,
        link: Link,
        config: HilConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_event: Callable[[int, str], None] | None = None,
        protocol: str = "px4",
        record: Callable[[tuple], None] | None = None,
        defer_samples: bool = False,
    ) -> None:
        """record: as MavlinkVehicle's (sitl.records): the state at every step, the frames
        on the port ("hil", in and out) and the events, for a fleet's MCAP log.

        defer_samples: send each step's sensor sample at the start of the next tick rather than at once.
        A live fleet sends at once (the controller computes while the worker steps the other vehicles);
        a lockstep run defers, so that what its other peers (a formation daemon) send to the controller
        between two steps reaches it before the sample it answers: the run is then reproducible."""
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        self.protocol = protocol
        self.record = record
        check_physics_rate(sim.physics_rate_hz, SENSOR_RATE_HZ, tick_name="the simulator port's sensor rate")
        self.sim = sim
        self.sysid = sysid
        self.link = link
        self.config = config or HilConfig()
        self.stats = HilStats()
        self._clock = clock
        self._on_event = on_event
        self._steps = sim.physics_rate_hz // SENSOR_RATE_HZ
        self._parser = M.MAVLink(None)
        self._parser.robust_parsing = True
        self._out = M.MAVLink(None, srcSystem=sysid, srcComponent=COMPID_SIMULATOR)
        self._encode = PayloadEncoder(self._out)  # messages without text packed once, as the endpoint builds them
        self.controller_sysid: int | None = None
        self.armed = False
        self.commands = [0.0] * len(sim.airframe.rotors)
        self._awaiting = False  # a HIL_SENSOR went out and its controls have not come
        self._sample_due = True  # the sample of now has not gone out yet
        self.defer_samples = defer_samples
        self._heard_wall = clock()
        self._controls_came = False  # the timeout counts from the first controls: PX4 starts its modules late
        self.lost = False
        self.crashed = False
        self._state_interval_us: int | None = None  # HIL_STATE_QUATERNION, when the controller asks
        self._next_state_us = 0
        self._next_heartbeat_us = 0
        self._mag = (0.0, 0.0, 0.0)
        self._baro = (101325.0, 15.0)

    @property
    def started(self) -> bool:
        """The controller's first frame came: the simulator serves it."""
        return self.controller_sysid is not None

    def tick(self) -> bool:
        """Read the link; step one sensor period if the lockstep allows. True if the physics stepped."""
        self._read()
        if not self.started:
            return False
        if self._sample_due:  # the first sample starts the controller's clock
            self._serve_sample()
            self._read()
        if self._awaiting and not self.lost:
            if not self._controls_came or self._clock() - self._heard_wall < self.config.controller_timeout_s:
                return False
            self._lose()
        flown = self.armed and not self.lost and not self.crashed
        commands = self.commands if flown else [0.0] * len(self.commands)
        truth = self.sim.step_n(commands, self._steps)
        self.stats.steps += 1
        if self.record is not None:
            self.record(("state", truth.time_us, self.sysid, self._state_record(truth, commands)))
        self._sample_due = True
        if not self.defer_samples:
            self._serve_sample()
        return True

    def step_in_lockstep(self, connect_timeout_s: float) -> None:
        """Tick until the physics has stepped: the controller's controls came, or it was lost (the vehicle then steps
        unflown). The link is polled for LOCKSTEP_POLL_S, then read as select wakes (every 2 ms at the latest).
        Raises TimeoutError if no controller has connected within connect_timeout_s (wall s)."""
        started = time.monotonic()
        poll_until = time.perf_counter() + LOCKSTEP_POLL_S
        while not self.tick():
            if time.perf_counter() < poll_until:
                continue
            if not self.started and time.monotonic() - started > connect_timeout_s:
                host, port = self.link.local
                raise TimeoutError(f"vehicle {self.sysid}: no flight controller connected to the simulator port "
                                   f"tcp {host}:{port} within {connect_timeout_s:g} s")  # fmt: skip
            select.select(self.link.sockets(), [], [], 0.002)

    def _serve_sample(self) -> None:
        """The sensor sample of now to the controller, whose controls the lockstep then waits for."""
        self._sample_due = False
        if self.sim.time_us == 0:  # PX4's vehicle_imu refuses a sample stamped 0: the first is one step in
            self.sim.step_n([0.0] * len(self.commands), self._steps)
        self._send_sensors(self.sim.sensors(), self.sim.truth())
        self._awaiting = True
        self._heard_wall = self._clock()

    def _state_record(self, t: TruthState, commands: list[float]) -> tuple:
        return external_state_fields(t, commands, self.armed, "HIL (controller lost)" if self.lost else "HIL")

    # -- what a fleet worker asks of any vehicle it steps (as sitl.mavlink_vehicle.MavlinkVehicle) ---
    @property
    def physics(self) -> QuadrotorSim:
        return self.sim

    control_rate_hz = SENSOR_RATE_HZ

    @property
    def dropped(self) -> int:
        """Frames and controls received and dropped (malformed, foreign, NaN or out of range)."""
        return self.stats.bad_frames + self.stats.foreign + self.stats.bad_controls

    refused = 0  # there is no command to refuse on the simulator port

    @property
    def flying(self) -> bool:
        return self.armed and not self.sim.truth().on_ground

    def udp_links(self) -> list:
        return []  # one TCP port

    def crash(self, what: str) -> None:
        """An impact the world detected: the motors stop for good, whatever the controller sends (its own
        failure detector, if it has one, sees the impact in HIL_SENSOR)."""
        if not self.crashed:
            self.crashed = True
            self._event(Severity.CRITICAL, f"Simulator: crash ({what}), motors stopped")

    def fail(self, error: BaseException) -> str:
        """The vehicle stops for good (an internal error, a diverged physics): an event, and the line for
        the terminal. Its controller sees the connection close."""
        text = f"Simulator stopped: internal error: {type(error).__name__}: {error}"
        self._event(Severity.EMERGENCY, text)
        return f"vehicle {self.sysid} stopped at t={self.sim.time_us / 1e6:.3f} s: {text}"

    def close(self) -> None:
        self.link.close()

    # -- receiving --------------------------------------------------------------------------------
    def _read(self) -> None:
        for data in self.link.receive():
            if self.record is not None:
                self.record(("frame", self.sim.time_us, self.sysid, self.link.name, "in", bytes(data)))
            try:
                messages = parse_buffer(data, self._parser)
            except Exception:  # pymavlink raises bare MAVError on some garbage
                self.stats.bad_frames += 1
                continue
            for msg in messages:
                self._handle(msg)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats.bad_frames += 1
            return
        self.stats.frames_in += 1
        src = msg.get_srcSystem()
        if self.controller_sysid is None:
            # its first frame of any kind says who the controller is: PX4's SimulatorMavlink sends its
            # SET_MESSAGE_INTERVAL first and its HEARTBEAT only later, and waits on poll meanwhile
            self.controller_sysid = src
            self._event(Severity.INFO, f"Simulator: controller (system {src}) connected")
        if src != self.controller_sysid:
            self.stats.foreign += 1
            return
        if kind == "HIL_ACTUATOR_CONTROLS" and self.protocol == "px4":
            self._controls(msg)
        elif kind == "DEBUG_FLOAT_ARRAY" and self.protocol == "table1" and _name(msg.name) == TABLE1_IN:
            self._table1_inputs(msg)
        elif kind == "COMMAND_LONG" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and _is_state(msg.param1):
            interval = msg.param2  # us; 0: the default (PX4's 5000), -1: stop
            self._state_interval_us = None if interval < 0 else max(1, round(interval)) if interval else 5000

    def _controls(self, msg) -> None:
        values = msg.controls[: len(self.commands)]
        if not all(math.isfinite(c) and -1.0 <= c <= 1.0 for c in values):
            self.stats.bad_controls += 1
            return
        self._accept([min(1.0, max(0.0, c)) for c in values], bool(msg.mode & MODE_FLAG_ARMED))  # no reversing

    def _accept(self, commands: list[float], armed: bool) -> None:
        """Rotor commands (0..1) for the last sensor time: the lockstep may step."""
        self.stats.controls += 1
        self._controls_came = True
        self.armed = armed
        self.commands = commands
        self._awaiting = False
        self._heard_wall = self._clock()
        if self.lost:
            self.lost = False
            self._event(Severity.INFO, "Simulator: controller regained, lockstep resumes")

    def _table1_inputs(self, msg) -> None:
        rpm_max = [r.rpm_max for r in self.sim.airframe.rotors]
        inputs = msg.data[:4]
        if not all(math.isfinite(x) and abs(x) <= 2 * max(rpm_max) for x in inputs):
            self.stats.bad_controls += 1
            return
        rpm = table1_rotor_rpm(*inputs)
        self._accept(
            [min(1.0, max(0.0, w / top)) for w, top in zip(rpm, rpm_max, strict=True)], any(w > 0 for w in rpm)
        )

    def _lose(self) -> None:
        self.lost = True
        self.stats.lost += 1
        timeout = self.config.controller_timeout_s
        self._event(
            Severity.CRITICAL, f"Simulator: controller lost (no actuator controls for {timeout:g} s), motors cut"
        )

    def _event(self, severity: Severity, text: str) -> None:
        self.stats.events.append((self.sim.time_us, int(severity), text))
        if self.record is not None:
            self.record(("event", self.sim.time_us, self.sysid, int(severity), text))
        if self._on_event is not None:
            self._on_event(int(severity), text)

    # -- sending ----------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        self._batch.append(pack_frame(msg, self._out))
        self._out.seq = (self._out.seq + 1) % 256

    def _send_sensors(self, frame: SensorFrame, truth: TruthState) -> None:
        """One step's messages, in one write: on loopback TCP each write costs a wake-up of the controller."""
        self._batch: list[bytes] = []
        self._queue_step(frame, truth)
        data = b"".join(self._batch)
        self.link.send(data)
        if self.record is not None:
            self.record(("frame", truth.time_us, self.sysid, self.link.name, "out", data))

    def _queue_step(self, frame: SensorFrame, truth: TruthState) -> None:
        t = truth.time_us
        if t >= self._next_heartbeat_us:
            self._next_heartbeat_us = t + HEARTBEAT_PERIOD_US
            self._send(self._encode.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        if self.protocol == "table1":
            self._send(self._encode.debug_float_array_encode(t, TABLE1_OUT, 0, table1_outputs(truth) + [0.0] * 46))
            self.stats.sensors_out += 1
            return
        self._send(self._hil_sensor(frame))
        self.stats.sensors_out += 1
        if frame.gps is not None:
            self._send(self._hil_gps(frame))
        if self._state_interval_us is not None and t >= self._next_state_us:
            self._next_state_us = t + self._state_interval_us
            self._send(self._hil_state(truth))

    def _hil_sensor(self, frame: SensorFrame):
        fields = ACCEL | GYRO
        if frame.mag is not None:
            self._mag = frame.mag.field_gauss
            fields |= MAG
        if frame.baro is not None:
            self._baro = (frame.baro.pressure_pa, frame.baro.temperature_c)
            fields |= BARO
        (ax, ay, az), (gx, gy, gz) = frame.imu.accel_m_s2, frame.imu.gyro_rad_s
        pressure_pa, temperature_c = self._baro
        return self._encode.hil_sensor_encode(
            frame.imu.time_us, ax, ay, az, gx, gy, gz, *self._mag,
            pressure_pa / 100.0, 0.0, pressure_altitude_m(pressure_pa), temperature_c, fields, 0,
        )  # fmt: skip

    def _hil_gps(self, frame: SensorFrame):
        g = frame.gps
        vn, ve, vd = g.vel_ned_m_s
        ground = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100) if ground > 0.1 else 65535
        return self._encode.hil_gps_encode(
            g.time_us, g.fix_type, round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000),
            _u16(g.eph_m * 100), _u16(g.epv_m * 100), _u16(ground * 100),
            round(vn * 100), round(ve * 100), round(vd * 100), cog, g.satellites, 0, 0,
        )  # fmt: skip

    def _hil_state(self, truth: TruthState):
        q = quat_from_euler(*truth.euler_rad)
        p, qr, r = truth.rates_frd_rad_s
        vn, ve, vd = truth.velocity_ned_m_s
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        ax, ay, az = (_i16(a / GRAVITY * 1000) for a in truth.accel_frd_m_s2)
        return self._encode.hil_state_quaternion_encode(
            truth.time_us, q, p, qr, r, round(truth.lat_deg * 1e7), round(truth.lon_deg * 1e7),
            round(truth.alt_m * 1000), _i16(vn * 100), _i16(ve * 100), _i16(vd * 100),
            _u16(speed * 100), _u16(speed * 100), ax, ay, az,
        )  # fmt: skip


def _name(raw) -> bytes:
    """A MAVLink char[] field as bytes without its NUL padding."""
    data = raw.encode() if isinstance(raw, str) else bytes(raw)
    return data.split(b"\0", 1)[0]


def _is_state(msg_id: float) -> bool:
    return math.isfinite(msg_id) and int(msg_id) == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION


def _u16(x: float) -> int:
    return max(0, min(65535, round(x)))


def _i16(x: float) -> int:
    return max(-32768, min(32767, round(x)))
