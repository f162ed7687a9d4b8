"""The flight controller's side of PX4's simulator protocol: our autopilot flying any PX4-protocol simulator.

PX4 SITL meets its simulators (Gazebo, jMAVSim, Pegasus, mavfleet.sitl.hil) through its
simulator_mavlink module; this is that module for our autopilot, after PX4's
src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp:

- connect as a TCP client to the simulator (port 4560 + instance), retrying until it listens;
  send HEARTBEAT, then COMMAND_LONG SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us) as PX4 does;
- each HIL_SENSOR is one control tick: accel/gyro always, the magnetometer when `fields_updated`
  has 0b111000000, the barometer when it has 0b1101000000000 (hPa to Pa); HIL_GPS becomes the next
  tick's GPS sample (degE7, mm, cm/s, eph/epv in cm to SI); time is HIL_SENSOR's time_usec, the
  simulator's clock (lockstep);
- answer each HIL_SENSOR with HIL_ACTUATOR_CONTROLS: `controls[0..3]` the motor outputs 0..1 in the
  airframe's rotor order (PX4's quad-X order), `mode` bit 128 when armed, `flags` bit 0 (lockstep).

Between the two, the autopilot's MAVLink endpoint reads its API links and sends its telemetry, so
a formation daemon (or QGroundControl, MAVSDK) commands it as it would a PX4 SITL instance. The
order is fixed (tick, endpoint, then the controls): on loopback, whatever the endpoint sent has
reached its peer before the simulator steps again, so a lockstep run stays reproducible.

Frames that do not parse are dropped and counted; a HIL_SENSOR with a non-finite value is not fed
to the estimator (counted, and answered with the last controls so the simulator's lockstep goes on).
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.autopilot import Autopilot
from mavfleet.autopilot.hal import BaroSample, GpsSample, ImuSample, MagSample, SensorFrame
from mavfleet.autopilot.mavlink import Link, MavlinkEndpoint
from mavfleet.logs.frame_decoder import parse_buffer

MAG, BARO = 0b111000000, 0b1101000000000
MODE_FLAG_ARMED = 128
LOCKSTEP_FLAG = 1
STATE_INTERVAL_US = 5000  # what PX4 asks the simulator for HIL_STATE_QUATERNION


@dataclass
class SimulatorLinkStats:
    sensors: int = 0  # HIL_SENSOR ticks flown
    gps: int = 0  # HIL_GPS taken
    bad_frames: int = 0  # did not parse
    bad_sensors: int = 0  # non-finite HIL_SENSOR or HIL_GPS values: not fed to the estimator


def connect(host: str, port: int, timeout_s: float = 60.0) -> socket.socket:
    """A TCP connection to the simulator, retried every 0.2 s until it listens (as PX4 does)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=1.0)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return sock
        except OSError:
            if time.monotonic() > deadline:
                raise ConnectionError(f"no simulator on tcp {host}:{port} after {timeout_s:g} s") from None
            time.sleep(0.2)


def sensor_frame(msg, gps: GpsSample | None) -> SensorFrame | None:
    """A HIL_SENSOR (and the last HIL_GPS) as the autopilot's SensorFrame; None if a value is not finite."""
    values = (msg.xacc, msg.yacc, msg.zacc, msg.xgyro, msg.ygyro, msg.zgyro, msg.xmag, msg.ymag, msg.zmag,
              msg.abs_pressure, msg.temperature)  # fmt: skip
    if not all(math.isfinite(v) for v in values):
        return None
    t = msg.time_usec
    imu = ImuSample(t, (msg.xgyro, msg.ygyro, msg.zgyro), (msg.xacc, msg.yacc, msg.zacc))
    fields = msg.fields_updated
    mag = MagSample(t, (msg.xmag, msg.ymag, msg.zmag)) if fields & MAG == MAG else None
    baro = BaroSample(t, msg.abs_pressure * 100.0, msg.temperature) if fields & BARO == BARO else None
    return SensorFrame(imu, baro, mag, gps)


def gps_sample(msg) -> GpsSample | None:
    """A HIL_GPS in SI units (PX4's: degE7, mm, cm/s, eph/epv cm); None if it is not a fix we can use."""
    if msg.fix_type < 2:
        return None
    return GpsSample(msg.time_usec, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                     (msg.vn * 0.01, msg.ve * 0.01, msg.vd * 0.01), msg.eph * 0.01, msg.epv * 0.01,
                     msg.fix_type, msg.satellites_visible)  # fmt: skip


class SimulatorLink:
    """Our autopilot and its MAVLink endpoint on `links`, stepped by a PX4-protocol simulator over one TCP socket.

    boot() builds the flight software, at start and again when a command reboots it (the parameters
    it was built with persist in it, as PX4's do)."""

    def __init__(
        self,
        sock: socket.socket,
        boot: Callable[[], Autopilot],
        sysid: int,
        links: list[Link],
        strict_handlers: bool = False,
    ) -> None:
        self.sock = sock
        self.sysid = sysid
        self._boot = boot
        self.stats = SimulatorLinkStats()
        self._mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self._mav.robust_parsing = True
        self._gps: GpsSample | None = None
        self.strict_handlers = strict_handlers  # MavlinkEndpoint's
        self._start(links)

    def _start(self, links: list[Link]) -> None:
        self.autopilot = self._boot()
        self.endpoint = MavlinkEndpoint(self.autopilot, self.sysid, links, strict_handlers=self.strict_handlers)
        self._commands = [0.0] * self.autopilot.rotor_count

    def hello(self) -> None:
        """What PX4 sends first: a HEARTBEAT (the simulator serves nothing before it) and the state interval."""
        self._send(self._mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE))
        self._send(self._mav.command_long_encode(0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                 M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, STATE_INTERVAL_US,
                                                 0, 0, 0, 0, 0))  # fmt: skip

    def run(self, until_s: float | None = None, idle_timeout_s: float = 30.0) -> None:
        """Fly until the simulator closes the connection, stays silent idle_timeout_s (wall), or its clock
        passes until_s (simulated s)."""
        self.sock.settimeout(idle_timeout_s)
        while True:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                return
            if not data:
                return
            for msg in self._parse(data):
                kind = msg.get_type()
                if kind == "HIL_GPS":
                    self._take_gps(msg)
                elif kind == "HIL_SENSOR":
                    self._tick(msg)
                    if until_s is not None and msg.time_usec * 1e-6 >= until_s:
                        return

    def _parse(self, data: bytes) -> list:
        try:
            messages = parse_buffer(data, self._mav)
        except Exception:  # pymavlink raises bare MAVError on some garbage
            self.stats.bad_frames += 1
            return []
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        self.stats.bad_frames += len(messages) - len(good)
        return good

    def _take_gps(self, msg) -> None:
        values = (msg.lat, msg.lon, msg.alt, msg.vn, msg.ve, msg.vd, msg.eph, msg.epv)
        if not all(math.isfinite(v) for v in values):
            self.stats.bad_sensors += 1
            return
        self._gps = gps_sample(msg)
        self.stats.gps += self._gps is not None

    def _tick(self, msg) -> None:
        frame = sensor_frame(msg, self._gps)
        if frame is None:
            self.stats.bad_sensors += 1
        else:
            self._gps = None
            self._commands = self.autopilot.update(frame)
            self.stats.sensors += 1
        self.endpoint.update(msg.time_usec)
        if self.autopilot.commander.reboot_requested:
            self._start(self.endpoint.links)
        controls = list(self._commands) + [0.0] * (16 - len(self._commands))
        mode = (MODE_FLAG_ARMED if self.autopilot.commander.armed else 0) | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self._send(self._mav.hil_actuator_controls_encode(msg.time_usec, controls, mode, LOCKSTEP_FLAG))

    def _send(self, msg) -> None:
        self.sock.sendall(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256

    def close(self) -> None:
        self.sock.close()
        for link in self.endpoint.links:
            link.close()
