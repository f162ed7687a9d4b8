"""A test double of ArduCopter over MAVLink: what the daemon sees and what it is answered, frame for frame, on a real
UDP socket, with a kinematic vehicle behind it. Each behaviour is ArduPilot's (4.5), from its source:

- HEARTBEAT at 1 Hz: MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode the mode's number
  (ArduCopter/mode.h), base_mode CUSTOM_MODE_ENABLED | STABILIZE_ENABLED (| SAFETY_ARMED) (GCS_MAVLink_Copter.cpp
  base_mode);
- boot: STABILIZE; a mode set before "ArduPilot Ready" is lost then (the vehicle starts in STABILIZE); the EKF's
  origin and position come later (ekf_ready_s): until then GUIDED is refused, ACK FAILED and "Mode change to GUIDED
  failed: requires position" (ArduCopter/mode.cpp, Copter::set_mode, mode_change_failed), and arming is refused, ACK
  FAILED and "PreArm: Need Position Estimate" (AP_Arming_Copter::mandatory_gps_checks; GCS_Common.cpp
  handle_command_component_arm_disarm answers FAILED);
- LOCAL_POSITION_NED only at the interval asked with SET_MESSAGE_INTERVAL (or its stream group with
  REQUEST_DATA_STREAM), never unasked; GPS_GLOBAL_ORIGIN on MAV_CMD_REQUEST_MESSAGE once the origin is set;
  ATTITUDE and EXTENDED_SYS_STATE at their asked intervals too (GCS_Common.cpp handle_command_set_message_interval;
  an interval of -1 stops a message);
- MAV_CMD_NAV_TAKEOFF: FAILED unless armed in GUIDED (GCS_MAVLink_Copter.cpp, MAV_CMD_NAV_TAKEOFF;
  Mode::do_user_takeoff), then a climb at WPNAV_SPEED_UP (2.5 m/s) to param7 m above where it stood;
- armed on the ground without a take-off, it disarms after DISARM_DELAY (10 s) (ArduCopter/motors.cpp,
  auto_disarm_check);
- SET_POSITION_TARGET_LOCAL_NED, ignored out of GUIDED, read as ArduCopter reads it (GCS_MAVLink_Copter.cpp
  handle_message_set_position_target_local_ned: any position bit set ignores the position); a velocity target stops
  after GUID_TIMEOUT (3 s) without another (ModeGuided);
- LAND: a descent at LAND_SPEED (0.5 m/s), disarmed on touchdown (ArduCopter/mode_land.cpp, with the land
  detector's disarm); the HEARTBEAT shows it.
"""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as M

from mavfleet.formation.dialects import CopterMode

STABILIZE, GUIDED, LAND = CopterMode.STABILIZE, CopterMode.GUIDED, CopterMode.LAND
WPNAV_SPEED_UP, LAND_SPEED, DISARM_DELAY_S, GUID_TIMEOUT_S = 2.5, 0.5, 10.0, 3.0
VELOCITY_TAU_S = 0.4  # the kinematic vehicle's first-order velocity response
POS_GAIN_1_S = 1.0  # and its position loop, for a position target


@dataclass
class ArduCopterDouble:
    """One ArduCopter on UDP: it sends to the daemon's port and reads the daemon's frames on its own socket."""

    daemon_port: int
    sysid: int = 1
    ready_s: float = 1.0  # "ArduPilot Ready": a mode set before is lost
    ekf_ready_s: float = 3.0  # the EKF has its origin and a position
    origin: tuple[int, int, int] = (473977420, 85455940, 488000)  # degE7, degE7, mm
    time_s: float = 0.0
    mode: int = STABILIZE
    armed: bool = False
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # NED m from the EKF origin
    velocity: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    prearm_failure: str = ""  # a pre-arm check that fails for good, as "PreArm: <it>"
    autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    texts: list[str] = field(default_factory=list)
    acks: list[tuple[int, int]] = field(default_factory=list)  # (command, result) as answered
    targets: list[tuple[int, tuple]] = field(default_factory=list)  # (type_mask, (x, y, z, vx, vy, vz)) in GUIDED
    track: list[tuple[float, float, float]] = field(default_factory=list)  # (north, east, down) m, every step

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = M.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.intervals: dict[int, float] = {}  # msg id -> s
        self.next_due: dict[int, float] = {}
        self.next_heartbeat_s = 0.0
        self.mode_set_early = False
        self.takeoff_to: float | None = None  # down (m) of a take-off under way
        self.velocity_target: tuple[float, float, float] | None = None
        self.velocity_target_at_s = -math.inf
        self.position_target: tuple[float, float, float] | None = None
        self.armed_on_ground_s: float | None = None
        self.airborne = False

    # -- the loop ------------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """dt of the vehicle's time: read what came, move, send what is due."""
        self._read()
        if self.mode_set_early and self.time_s >= self.ready_s:
            self.mode_set_early, self.mode = False, STABILIZE  # boot ends in the mode it starts in
            self._text(M.MAV_SEVERITY_INFO, "ArduPilot Ready")
        self._move(dt)
        self.track.append(tuple(self.position))
        self.time_s += dt
        if self.time_s >= self.next_heartbeat_s:
            self.next_heartbeat_s = self.time_s + 1.0
            self._heartbeat()
        for msg_id, interval in self.intervals.items():
            if self.time_s >= self.next_due.get(msg_id, 0.0):
                self.next_due[msg_id] = self.time_s + interval
                self._stream(msg_id)

    @property
    def ekf_ready(self) -> bool:
        return self.time_s >= self.ekf_ready_s

    def _move(self, dt: float) -> None:
        on_ground = self.position[2] >= 0.0 and not self.airborne
        if self.armed and on_ground and self.takeoff_to is None:
            self.armed_on_ground_s = self.armed_on_ground_s if self.armed_on_ground_s is not None else self.time_s
            if self.time_s - self.armed_on_ground_s >= DISARM_DELAY_S:
                self.armed, self.armed_on_ground_s = False, None
        want = [0.0, 0.0, 0.0]
        if not self.armed:
            pass
        elif self.mode == LAND:
            want = [0.0, 0.0, LAND_SPEED]
        elif self.takeoff_to is not None:
            want = [0.0, 0.0, -WPNAV_SPEED_UP]
            if self.position[2] <= self.takeoff_to:
                self.takeoff_to, self.position_target = None, (self.position[0], self.position[1], self.takeoff_to)
        elif self.mode == GUIDED and self.velocity_target is not None:
            if self.time_s - self.velocity_target_at_s > GUID_TIMEOUT_S:
                self.velocity_target, self.position_target = None, tuple(self.position)  # stops, and holds
            else:
                want = list(self.velocity_target)
        if self.armed and self.mode == GUIDED and self.velocity_target is None and self.takeoff_to is None \
                and self.position_target is not None:  # fmt: skip
            want = [POS_GAIN_1_S * (t - p) for t, p in zip(self.position_target, self.position, strict=True)]
        for k in range(3):
            self.velocity[k] += (want[k] - self.velocity[k]) * min(1.0, dt / VELOCITY_TAU_S)
            self.position[k] += self.velocity[k] * dt
        if self.position[2] < -0.1:
            self.airborne = True
        if self.position[2] >= 0.0:  # the ground
            self.position[2], self.velocity[2] = 0.0, min(0.0, self.velocity[2])
            if self.airborne:
                self.airborne = False
                if self.mode == LAND and self.armed:
                    self.armed = False  # LAND disarms on touchdown

    # -- receiving ---------------------------------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                data, peer = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.daemon_addr = peer
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and getattr(m, "target_system", self.sysid) in (0, self.sysid):
                    self._handle(m)

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind == "COMMAND_LONG":
            self._ack(m.command, self._command(m))
        elif kind == "SET_POSITION_TARGET_LOCAL_NED" and self.mode == GUIDED:
            self._target(m)
        elif kind == "REQUEST_DATA_STREAM" and m.req_stream_id == M.MAV_DATA_STREAM_POSITION and m.start_stop:
            self.intervals[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED] = 1.0 / max(1, m.req_message_rate)

    def _command(self, m) -> int:
        c = m.command
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            if m.param2 < 0:
                self.intervals.pop(int(m.param1), None)
            else:
                self.intervals[int(m.param1)] = m.param2 * 1e-6
            return M.MAV_RESULT_ACCEPTED
        if c == M.MAV_CMD_REQUEST_MESSAGE:
            if int(m.param1) == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN and self.ekf_ready:
                self._send(self.mav.gps_global_origin_encode(*self.origin, int(self.time_s * 1e6)))
                return M.MAV_RESULT_ACCEPTED
            return M.MAV_RESULT_FAILED
        if c == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(int(m.param2))
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 != 1.0:
                self.armed = False
                return M.MAV_RESULT_ACCEPTED
            if not self.ekf_ready or self.prearm_failure:
                self._text(M.MAV_SEVERITY_CRITICAL, f"PreArm: {self.prearm_failure or 'Need Position Estimate'}")
                return M.MAV_RESULT_FAILED
            self.armed, self.armed_on_ground_s = True, self.time_s
            return M.MAV_RESULT_ACCEPTED
        if c == M.MAV_CMD_NAV_TAKEOFF:
            if not (self.armed and self.mode == GUIDED) or self.airborne:
                return M.MAV_RESULT_FAILED
            self.takeoff_to = self.position[2] - m.param7
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, mode: int) -> int:
        if mode == GUIDED and not self.ekf_ready:
            self._text(M.MAV_SEVERITY_WARNING, "Mode change to GUIDED failed: requires position")
            return M.MAV_RESULT_FAILED
        if mode not in (STABILIZE, GUIDED, LAND, CopterMode.LOITER, CopterMode.RTL, CopterMode.BRAKE):
            return M.MAV_RESULT_FAILED
        self.mode = mode
        self.mode_set_early = self.time_s < self.ready_s
        if mode != GUIDED:
            self.velocity_target = self.position_target = None
        return M.MAV_RESULT_ACCEPTED

    def _target(self, m) -> None:
        mask = m.type_mask
        self.targets.append((mask, (m.x, m.y, m.z, m.vx, m.vy, m.vz)))
        pos_ignore, vel_ignore = bool(mask & 0b111), bool(mask & 0b111000)
        if pos_ignore and not vel_ignore:
            self.velocity_target, self.velocity_target_at_s = (m.vx, m.vy, m.vz), self.time_s
        elif not pos_ignore:
            self.velocity_target, self.position_target = None, (m.x, m.y, m.z)

    # -- sending -----------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        addr = getattr(self, "daemon_addr", None) or ("127.0.0.1", self.daemon_port)
        self.sock.sendto(msg.pack(self.mav), addr)

    def _ack(self, command: int, result: int) -> None:
        self.acks.append((command, result))
        self._send(self.mav.command_ack_encode(command, result, 0, 0, 0, 0))

    def _text(self, severity: int, text: str) -> None:
        self.texts.append(text)
        self._send(self.mav.statustext_encode(severity, text.encode()))

    def _heartbeat(self) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        state = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        self._send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, self.autopilot, base, self.mode, state))

    def _stream(self, msg_id: int) -> None:
        ms = int(self.time_s * 1000)
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED and self.ekf_ready:
            self._send(self.mav.local_position_ned_encode(ms, *self.position, *self.velocity))
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            self._send(self.mav.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        elif msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = M.MAV_LANDED_STATE_IN_AIR if self.airborne else M.MAV_LANDED_STATE_ON_GROUND
            self._send(self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed))

    def close(self) -> None:
        self.sock.close()
