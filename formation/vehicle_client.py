"""The daemon's MAVLink client for one vehicle: what it reports, and the standard messages that command it.

It works over any byte link with `receive() -> list[bytes]` and `send(bytes)`: `connect(url)`
opens one from a MAVSDK-style URL (udpin://0.0.0.0:14540, udpout://host:port, tcp://host:port,
serial:///dev/ttyACM0:57600) through pymavlink's mavutil, so a real PX4 or ArduPilot vehicle over a
radio works as a simulated one; lockstep runs hand it an in-memory link. Only standard messages that
PX4 and ArduPilot accept are sent: COMMAND_LONG, SET_POSITION_TARGET_LOCAL_NED and (for older
ArduPilot firmware) REQUEST_DATA_STREAM; what each autopilot is asked, and how, is formation.dialects'.
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.mavlink_frames import IFLAG_SIGNED, INVALID_SIGNATURE, signing_timestamp_now, v2_frame_size

M = mavlink
DAEMON_SYSID = 250
DAEMON_COMPID = M.MAV_COMP_ID_ONBOARD_COMPUTER
IGNORE_POSITION = 0b111
IGNORE_XY = 0b011
IGNORE_ACCELERATION = 0b1_1100_0000
IGNORE_YAW = 1 << 10
IGNORE_YAW_RATE = 1 << 11
RECONNECT_S = 1.0  # a TCP link the vehicle closed is dialled again this often
RECONNECT_TIMEOUT_S = 0.2  # the longest the daemon waits for such a dial to connect
ATTITUDE_RATES_IGNORED = 0b111  # SET_ATTITUDE_TARGET type_mask: body roll, pitch and yaw rate ignored


class ByteLink(Protocol):
    def receive(self) -> list[bytes]: ...
    def send(self, data: bytes) -> None: ...


class MavutilLink:
    """A pymavlink mavutil connection (UDP, TCP, serial) as a byte link.

    A TCP link the vehicle closes (ArduPilot SITL exiting or restarting; a telemetry bridge going away) is dialled
    again every RECONNECT_S, as MAVProxy's --autoreconnect does, without blocking the daemon: pymavlink's own recv
    would print "EOF on TCP socket" on every call and its socket would stay readable, a busy loop."""

    def __init__(self, url: str) -> None:
        self.url = self.name = url
        self.conn = mavutil.mavlink_connection(mavutil_address(url), source_system=DAEMON_SYSID)
        self._tcp = isinstance(self.conn, mavutil.mavtcp)
        self._closed_at = 0.0  # monotonic s when the TCP peer closed the link (dialled again RECONNECT_S later)
        self.reconnects = 0  # TCP links dialled again after the vehicle closed them

    def receive(self) -> list[bytes]:
        if self._tcp:
            return self._receive_tcp()
        out = []
        for _ in range(256):
            data = self.conn.recv(65535)
            if not data:
                break
            out.append(bytes(data))
        return out

    def _receive_tcp(self) -> list[bytes]:
        port = self.conn.port
        if port is None:
            self._redial()
            return []
        out = []
        for _ in range(256):
            try:
                data = port.recv(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # reset by the peer
                data = b""
            if not data:  # closed by the peer
                port.close()
                self.conn.port, self._closed_at = None, time.monotonic()
                break
            out.append(data)
        return out

    def _redial(self) -> None:
        if time.monotonic() - self._closed_at < RECONNECT_S:
            return
        try:
            sock = socket.create_connection(self.conn.destination_addr, timeout=RECONNECT_TIMEOUT_S)
        except OSError:
            self._closed_at = time.monotonic()
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn.port, self.conn.fd = sock, sock.fileno()
        self.reconnects += 1

    def send(self, data: bytes) -> None:
        # pymavlink's write drops what goes to a closed TCP link (lost, as over a radio)
        with contextlib.suppress(OSError):  # udpin before the vehicle's first datagram has no address yet
            self.conn.write(data)

    def fileno(self) -> int | None:
        """The descriptor to wait on for what the vehicle sends (select); None while a closed TCP link waits to be
        dialled again."""
        if self._tcp:
            return self.conn.port.fileno() if self.conn.port is not None else None
        return self.conn.fd

    def close(self) -> None:
        if not self._tcp or self.conn.port is not None:
            self.conn.close()


def mavutil_address(url: str) -> str:
    """MAVSDK-style URL to a mavutil address: udpin://0.0.0.0:14540 -> udpin:0.0.0.0:14540."""
    for scheme, prefix in (("udpin://", "udpin:"), ("udpout://", "udpout:"), ("udp://", "udpin:"), ("tcp://", "tcp:")):
        if url.startswith(scheme):
            return prefix + url[len(scheme) :]
    if url.startswith("serial://"):
        device, _, baud = url[len("serial://") :].rpartition(":")
        return f"{device},{baud}" if device else url[len("serial://") :]
    return url


USED_MESSAGES = frozenset(
    {
        M.MAVLINK_MSG_ID_HEARTBEAT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        M.MAVLINK_MSG_ID_ATTITUDE,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_COMMAND_ACK,
        M.MAVLINK_MSG_ID_STATUSTEXT,
    }
)


def _without_unused_frames(data: bytes) -> tuple[bytes, list[int]]:
    """The datagram less its whole MAVLink 2 frames of messages the client never reads, and the ids of those.

    Decoding (and checking the CRC of) the telemetry a daemon ignores is most of its MAVLink cost, and a
    vehicle's datagram holds several frames (sitl UdpLink, ArduPilot, MAVProxy). A datagram that is not whole
    MAVLink 2 frames end to end (MAVLink 1, a cut frame, bytes between) comes back whole, for the parser.
    """
    kept: list[bytes] = []
    skipped: list[int] = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != 0xFD or i + 12 > n:
            return data, []
        size = v2_frame_size(data, i)
        if i + size > n:
            return data, []
        msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        if msg_id in USED_MESSAGES:
            kept.append(data[i : i + size])
        else:
            skipped.append(msg_id)
        i += size
    return (b"".join(kept), skipped) if skipped else (data, skipped)


def _same_params(a: list[float], b: list[float]) -> bool:
    """Equal, NaN as NaN (NAV_LAND's unset position)."""
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True))


@dataclass
class LocalState:
    """LOCAL_POSITION_NED and ATTITUDE: the vehicle's own local frame (NED m, m/s, rad)."""

    time_boot_ms: int = 0
    position_ned_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    rates_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


CLOCK_WINDOW_S = 2.0  # daemon seconds over which the rate of a vehicle's clock is measured


@dataclass
class VehicleClock:
    """A vehicle's clock (its time_boot_ms) seen from the daemon's: how fast it runs, in vehicle seconds per daemon
    second (1 for a real vehicle, the speed of a SITL fleet, less when the fleet falls behind), measured from its
    telemetry over CLOCK_WINDOW_S. Vehicles do not share a clock (each counts from its own boot), so what one agent
    hears from another is aged on the daemon's clock and brought onto its own at this rate."""

    rate: float = 1.0
    _since: tuple[float, int] | None = None  # (daemon s, vehicle ms) where the window started

    def observe(self, now_s: float, vehicle_ms: int) -> None:
        """A telemetry stamp `vehicle_ms` read at daemon time now_s."""
        if self._since is None or vehicle_ms < self._since[1]:  # the first stamp, or the vehicle rebooted
            self._since = (now_s, vehicle_ms)
        elif now_s - self._since[0] >= CLOCK_WINDOW_S:
            self.rate = (vehicle_ms - self._since[1]) * 1e-3 / (now_s - self._since[0])
            self._since = (now_s, vehicle_ms)


@dataclass
class CommandAck:
    command: int
    result: int
    time_s: float


@dataclass
class VehicleClient:
    """Reads one vehicle's link; keeps its latest heartbeat, origin, local state, acks and texts."""

    link: ByteLink
    sysid: int
    url: str = ""
    heartbeat_at_s: float = -math.inf
    telemetry_at_s: float = -math.inf
    armed: bool = False
    custom_mode: int = 0
    autopilot: int | None = None  # HEARTBEAT's MAV_AUTOPILOT: which dialect the daemon speaks (formation.dialects)
    vehicle_type: int = M.MAV_TYPE_GENERIC  # HEARTBEAT's MAV_TYPE
    landed_state: int = M.MAV_LANDED_STATE_UNDEFINED
    origin: GeodeticPoint | None = None
    local: LocalState = field(default_factory=LocalState)
    acks: dict[int, CommandAck] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)
    last_alarm: str = ""  # the latest STATUSTEXT of severity CRITICAL or worse
    received: int = 0
    bad_frames: int = 0
    bad_signatures: int = 0  # of those, frames whose signature did not check with signing_key
    signs: bool = False  # the vehicle's heartbeats come signed: it drops what is not signed with its key
    from_others: int = 0  # messages from other systems or components on this link, ignored
    other_autopilots: set[int] = field(default_factory=set)  # sysids of other autopilots heard here (HEARTBEAT)
    skipped: int = 0  # whole frames of telemetry the daemon does not use, left undecoded
    unread: set[int] = field(default_factory=set)  # the ids of those frames since take_unread()
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing: sign and check with it
    clock: VehicleClock = field(default_factory=VehicleClock)

    def __post_init__(self) -> None:
        self._mav = M.MAVLink(None, srcSystem=DAEMON_SYSID, srcComponent=DAEMON_COMPID)
        self._mav.robust_parsing = True
        if self.signing_key is not None:  # as mavutil's setup_signing does
            s = self._mav.signing
            s.secret_key, s.sign_outgoing, s.timestamp = self.signing_key, True, signing_timestamp_now()
        self._confirmation: dict[int, tuple[int, list[float]]] = {}  # command -> its last confirmation, params

    # -- reading ---------------------------------------------------------------------------------
    def poll(self, now_s: float) -> int:
        """Parse what arrived; returns how many messages from the vehicle's autopilot."""
        n = 0
        for data in self.link.receive():
            data, skipped = _without_unused_frames(data)
            if skipped:
                self.skipped += len(skipped)
                self.unread.update(skipped)
            for m in parse_buffer(data, self._mav) if data else ():
                if m.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                    self.bad_signatures += getattr(m, "reason", "") == INVALID_SIGNATURE
                    continue
                if m.get_srcSystem() != self.sysid or m.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1:
                    self.from_others += 1
                    if m.get_msgId() == M.MAVLINK_MSG_ID_HEARTBEAT and m.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1:
                        self.other_autopilots.add(m.get_srcSystem())
                    continue
                n += 1
                self._take(m, now_s)
        self.received += n
        return n

    def _take(self, m, now_s: float) -> None:
        kind = m.get_msgId()
        if kind == M.MAVLINK_MSG_ID_HEARTBEAT:
            self.heartbeat_at_s = now_s
            self.signs = bool(m._header.incompat_flags & IFLAG_SIGNED)
            self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = m.custom_mode
            self.autopilot, self.vehicle_type = m.autopilot, m.type
        elif kind == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            self.telemetry_at_s = now_s
            self.local.time_boot_ms = m.time_boot_ms
            self.clock.observe(now_s, m.time_boot_ms)
            self.local.position_ned_m = (m.x, m.y, m.z)
            self.local.velocity_ned_m_s = (m.vx, m.vy, m.vz)
        elif kind == M.MAVLINK_MSG_ID_ATTITUDE:
            self.local.roll_rad, self.local.pitch_rad, self.local.yaw_rad = m.roll, m.pitch, m.yaw
            self.local.rates_frd_rad_s = (m.rollspeed, m.pitchspeed, m.yawspeed)
        elif kind == M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            self.origin = GeodeticPoint(m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3)
        elif kind == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            self.landed_state = m.landed_state
        elif kind == M.MAVLINK_MSG_ID_COMMAND_ACK:
            self.acks[m.command] = CommandAck(m.command, m.result, now_s)
        elif kind == M.MAVLINK_MSG_ID_STATUSTEXT:
            self.texts.append(m.text)
            if m.severity <= M.MAV_SEVERITY_CRITICAL:  # the latest alarm, its 50-character chunks joined
                chunk = m.text.rstrip("\0")
                self.last_alarm = self.last_alarm + chunk if getattr(m, "chunk_seq", 0) else chunk

    @property
    def has_position(self) -> bool:
        return math.isfinite(self.local.position_ned_m[0])

    @property
    def landed(self) -> bool:
        return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    # -- commanding ------------------------------------------------------------------------------
    def _send(self, msg) -> None:
        if self.signing_key is not None:
            self._mav.signing.timestamp = max(self._mav.signing.timestamp, signing_timestamp_now())
        self.link.send(msg.pack(self._mav))

    def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG to the autopilot; a resend of the same command with the same parameters raises its
        confirmation (the MAVLink command protocol), which tells the autopilot not to do it twice: the same
        command with other parameters (SET_MESSAGE_INTERVAL for another message) starts again at 0."""
        p = list(params) + [0.0] * (7 - len(params))
        last = self._confirmation.get(command)
        confirmation = last[0] + 1 if last is not None and _same_params(last[1], p) else 0
        self._confirmation[command] = (confirmation, p)
        self.acks.pop(command, None)
        self._send(M.MAVLink_command_long_message(self.sysid, 1, command, min(confirmation, 255), *p))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def stop_stream(self, msg_id: int) -> None:
        self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)  # the interval -1 stops it (MAVLink spec)

    def take_unread(self) -> set[int]:
        """The ids of the messages that came since the last call which the client does not read."""
        unread, self.unread = self.unread, set()
        return unread

    def arm(self) -> None:
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        """REQUEST_DATA_STREAM (deprecated by SET_MESSAGE_INTERVAL, which ArduPilot before 4.0 lacks): a group of
        messages (MAV_DATA_STREAM) at rate_hz."""
        self._send(M.MAVLink_request_data_stream_message(self.sysid, 1, stream_id, rate_hz, 1))

    def land(self) -> None:
        self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def position_velocity(self, pos_ned_m, vel_ned_m_s, yaw_rad: float, acc_ned_m_s2=None) -> None:
        """Position with velocity (and acceleration) feed-forward, vehicle's local NED; yaw NaN = keep heading."""
        mask = IGNORE_YAW_RATE | (IGNORE_YAW if math.isnan(yaw_rad) else 0)
        if acc_ned_m_s2 is None:
            mask |= IGNORE_ACCELERATION
            acc_ned_m_s2 = (0.0, 0.0, 0.0)
        self._send(
            M.MAVLink_set_position_target_local_ned_message(
                self.local.time_boot_ms, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, mask,
                *pos_ned_m, *vel_ned_m_s, *acc_ned_m_s2, 0.0 if math.isnan(yaw_rad) else yaw_rad, 0.0,
            )
        )  # fmt: skip

    def velocity_altitude(self, vel_ned_m_s, down_m: float, yaw_rad: float) -> None:
        """Horizontal velocity (NED m/s) at an altitude (local down, m) with its rate as feed-forward.

        PX4 flies it as a velocity setpoint in x, y and a position setpoint in z; yaw NaN = keep heading.
        """
        mask = IGNORE_XY | IGNORE_ACCELERATION | IGNORE_YAW_RATE | (IGNORE_YAW if math.isnan(yaw_rad) else 0)
        self._send(
            M.MAVLink_set_position_target_local_ned_message(
                self.local.time_boot_ms, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, mask,
                0.0, 0.0, down_m, *vel_ned_m_s, 0.0, 0.0, 0.0, 0.0 if math.isnan(yaw_rad) else yaw_rad, 0.0,
            )
        )  # fmt: skip

    def velocity(self, vel_ned_m_s, yaw_rad: float) -> None:
        """Velocity only (NED m/s), as PX4 flies a pure velocity setpoint; yaw NaN = keep heading."""
        mask = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW_RATE | (IGNORE_YAW if math.isnan(yaw_rad) else 0)
        self._send(
            M.MAVLink_set_position_target_local_ned_message(
                self.local.time_boot_ms, self.sysid, 1, M.MAV_FRAME_LOCAL_NED, mask,
                0.0, 0.0, 0.0, *vel_ned_m_s, 0.0, 0.0, 0.0, 0.0 if math.isnan(yaw_rad) else yaw_rad, 0.0,
            )
        )  # fmt: skip

    def attitude_target(self, q_wxyz, thrust: float) -> None:
        """An attitude (quaternion w, x, y, z, NED to FRD) and a thrust 0..1: SET_ATTITUDE_TARGET, body rates
        ignored."""
        self._send(M.MAVLink_set_attitude_target_message(self.local.time_boot_ms, self.sysid, 1,
                                                         ATTITUDE_RATES_IGNORED, list(q_wxyz), 0.0, 0.0, 0.0,
                                                         thrust))  # fmt: skip

    def rates_target(self, rates_frd_rad_s, thrust: float) -> None:
        """Body rates (FRD rad/s) and a thrust 0..1: SET_ATTITUDE_TARGET, the attitude ignored."""
        self._send(M.MAVLink_set_attitude_target_message(self.local.time_boot_ms, self.sysid, 1,
                                                         M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
                                                         [1.0, 0.0, 0.0, 0.0], *rates_frd_rad_s, thrust))  # fmt: skip

    def send_raw(self, frame: bytes) -> None:
        self.link.send(frame)
