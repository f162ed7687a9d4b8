"""One vehicle's MAVLink 2 endpoint: parse what arrives, answer, and stream telemetry.

    ep = MavlinkEndpoint(autopilot, sysid=1, links=[UdpLink(...), UdpLink(...)])
    ep.update(time_us)   # each control tick: handle input, send due messages

The endpoint knows only the autopilot and byte links, so sockets and in-memory pipes are
served alike. Malformed frames, MAVLink 1 frames and messages for other systems are dropped
and counted in `stats`; refused commands and setpoints are answered, counted and reported
by STATUSTEXT.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from autopilot.autopilot import Autopilot
from autopilot.events import CommandResult, Severity
from autopilot.mavlink import offboard, telemetry
from autopilot.mavlink.commands import Command, CommandService
from autopilot.mavlink.links import Link
from autopilot.mavlink.mission_service import MissionService
from autopilot.mavlink.param_service import ParamService
from logs.geodesy import LocalTangentPlane

log = logging.getLogger(__name__)
M = mavlink
COMPID_AUTOPILOT = 1
COMMAND_RETRY_WINDOW_S = 3.0
STREAM_PHASE_STEP_US = 37_000
REFUSAL_TEXT_PERIOD_S = 1.0  # at most one STATUSTEXT per second for repeated setpoint refusals
MISSION_MESSAGES = {
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
    "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "MISSION_ACK",
}  # fmt: skip
PARAM_MESSAGES = {"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"}


@dataclass
class EndpointStats:
    frames_in: int = 0
    frames_out: int = 0
    bad_frames: int = 0  # CRC errors, garbage, truncated
    mavlink1_frames: int = 0
    other_target: int = 0  # addressed to another system or component
    refused: int = 0  # commands and setpoints refused
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def dropped(self) -> int:
        return self.bad_frames + self.mavlink1_frames


@dataclass
class _LinkState:
    link: Link
    parser: mavlink.MAVLink
    encoder: mavlink.MAVLink
    intervals_us: dict[int, int]  # msg id -> interval; absent: not streamed
    next_due_us: dict[int, int]
    earliest_due_us: int = 0


class MavlinkEndpoint:
    def __init__(
        self,
        autopilot: Autopilot,
        sysid: int,
        links: list[Link],
        truth: Callable[[], object] | None = None,
        rates_hz: dict[int, float] | None = None,
        on_frame: Callable[[str, Link, bytes], None] | None = None,
        on_text: Callable[[int, str], None] | None = None,
    ) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be in [1, 255], got {sysid}")
        self.autopilot = autopilot
        self.sysid = sysid
        self.truth = truth
        self.stats = EndpointStats()
        self.fault = False
        self.time_us = 0
        self.on_frame = on_frame  # recorder hook: ("in"|"out", link, raw bytes)
        self.on_text = on_text  # recorder hook: every STATUSTEXT (severity, text)
        self._defaults = {mid: round(1e6 / hz) for mid, hz in (rates_hz or telemetry.DEFAULT_RATES_HZ).items()}
        self._links: list[_LinkState] = []
        for link in links:
            self.add_link(link)
        self.params = ParamService(self)
        self.missions = MissionService(self)
        self.commands = CommandService(self)
        self._recent_commands: dict[tuple[int, int, int], tuple[float, CommandResult]] = {}
        self._statustext_id = 0
        self._last_refusal_text_s = -math.inf
        self._frame: LocalTangentPlane | None = None

    # -- links ----------------------------------------------------------------------------------
    def add_link(self, link: Link) -> None:
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        encoder = M.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPID_AUTOPILOT)
        # each vehicle's streams start at their own phase, so a fleet's 1 Hz messages do not all fall on one tick
        phase = {mid: (self.sysid * STREAM_PHASE_STEP_US) % interval for mid, interval in self._defaults.items()}
        self._links.append(_LinkState(link, parser, encoder, dict(self._defaults), phase))

    @property
    def links(self) -> list[Link]:
        return [s.link for s in self._links]

    def encoder(self, link: Link) -> mavlink.MAVLink:
        return self._state(link).encoder

    def _state(self, link: Link) -> _LinkState:
        for s in self._links:
            if s.link is link:
                return s
        raise KeyError(link.name)

    # -- the loop ----------------------------------------------------------------------------------
    def update(self, time_us: int) -> None:
        """Handle everything received, then send what is due at this simulation time."""
        self.time_us = time_us
        for state in self._links:
            for data in state.link.receive():
                self._receive(state, data)
        self.params.update()
        self.missions.update()
        self._send_events()
        for state in self._links:
            self._stream(state)

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    @property
    def time_boot_ms(self) -> int:
        return self.time_us // 1000

    # -- receive ---------------------------------------------------------------------------------
    def _receive(self, state: _LinkState, data: bytes) -> None:
        if self.on_frame is not None:
            self.on_frame("in", state.link, data)
        try:
            messages = state.parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises bare MAVError on some garbage
            self.stats.bad_frames += 1
            return
        if state.link.datagrams:
            self._discard_partial(state.parser)
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
                continue
            if msg.get_msgbuf()[:1] == b"\xfe":
                self.stats.mavlink1_frames += 1
                continue
            self.stats.frames_in += 1
            self.stats.by_type[msg.get_type()] = self.stats.by_type.get(msg.get_type(), 0) + 1
            if not self._for_us(msg):
                self.stats.other_target += 1
                continue
            try:
                self._dispatch(state.link, msg)
            except Exception:  # a handler bug must not take the vehicle down
                log.exception("sysid %d: error handling %s", self.sysid, msg.get_type())
                self.stats.refused += 1

    def _discard_partial(self, parser: mavlink.MAVLink) -> None:
        """A datagram holds whole frames: bytes left over are a truncated frame, not a prefix."""
        if len(parser.buf) > parser.buf_index:
            self.stats.bad_frames += 1
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False

    def _for_us(self, msg) -> bool:  # noqa: ANN001
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and component in (0, COMPID_AUTOPILOT)

    def _dispatch(self, link: Link, msg) -> None:  # noqa: ANN001
        t = msg.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(link, msg)
        elif t in PARAM_MESSAGES:
            self.params.handle(link, msg)
        elif t in MISSION_MESSAGES:
            self.missions.handle(link, msg)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(lambda: offboard.local_ned(msg, self._estimate()))
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint(lambda: offboard.global_int(msg, self._estimate(), self.frame(), self.home_local()[2]))
        elif t == "SET_ATTITUDE_TARGET":
            self._setpoint(lambda: offboard.attitude_target(msg))
        elif t == "PING":
            self._ping(link, msg)
        elif t == "TIMESYNC" and msg.tc1 == 0:  # a request: answer with our (simulation) time
            self.send(link, self.encoder(link).timesync_encode(self.time_us * 1000, msg.ts1))

    def _estimate(self):  # noqa: ANN202
        est = self.autopilot.estimate
        if est is None or not est.position_valid:
            raise offboard.Refused("no position estimate yet")
        return est

    def _setpoint(self, decode: Callable[[], object]) -> None:
        try:
            sp = decode()
        except (offboard.Refused, ValueError) as exc:
            self.stats.refused += 1
            if self.time_s - self._last_refusal_text_s >= REFUSAL_TEXT_PERIOD_S:
                self._last_refusal_text_s = self.time_s
                self.statustext(Severity.WARNING, f"Offboard setpoint refused: {exc}")
            return
        self.autopilot.set_offboard(sp)

    def _ping(self, link: Link, msg) -> None:  # noqa: ANN001
        if msg.target_system == 0:  # a request; answers carry the requester as target
            self.send(
                link,
                self.encoder(link).ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()),
            )

    def _command(self, link: Link, msg) -> None:  # noqa: ANN001
        cmd = Command.from_message(msg)
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd.command)
        recent = self._recent_commands.get(key)
        if cmd.confirmation > 0 and recent is not None and self.time_s - recent[0] < COMMAND_RETRY_WINDOW_S:
            result = recent[1]  # a retry of one already done: answer, do not do it twice
        else:
            reply = self.commands.execute(cmd, link)
            result = reply.result
            if not reply.ok:
                self.stats.refused += 1
                if reply.reason and not self._reported_by_commander(reply.reason):
                    self.statustext(
                        Severity.CRITICAL if result is CommandResult.DENIED else Severity.WARNING, reply.reason
                    )
            self._recent_commands[key] = (self.time_s, result)
        self.send(link, self.encoder(link).command_ack_encode(
            cmd.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip

    def _reported_by_commander(self, reason: str) -> bool:
        return any(e.text == reason for e in self.autopilot.commander.events)

    # -- send ------------------------------------------------------------------------------------
    def send(self, link: Link, msg) -> None:  # noqa: ANN001
        data = msg.pack(self._state(link).encoder)
        link.send(data)
        self.stats.frames_out += 1
        if self.on_frame is not None:
            self.on_frame("out", link, data)

    def statustext(self, severity: Severity, text: str) -> None:
        """Send text to every link (chunked to 50 characters as the message requires)."""
        log.info("sysid %d: %s", self.sysid, text)
        if self.on_text is not None:
            self.on_text(int(severity), text)
        self._statustext_id = (self._statustext_id + 1) % 65536 or 1
        raw = text.encode("utf-8", "replace")
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)] or [b""]
        for state in self._links:
            for seq, chunk in enumerate(chunks):
                msg = state.encoder.statustext_encode(
                    int(severity), chunk, self._statustext_id if len(chunks) > 1 else 0, seq
                )
                self.send(state.link, msg)

    def refuse(self, text: str) -> None:
        """Report a refused request."""
        self.stats.refused += 1
        self.statustext(Severity.WARNING, text)

    def _send_events(self) -> None:
        for event in self.autopilot.drain_events():
            self.statustext(event.severity, event.text)
        est = self.autopilot.estimate
        if est is not None and not self.fault and not math.isfinite(sum(est.position_ned_m)):
            self.fault = True

    def can_stream(self, msg_id: int) -> bool:
        return msg_id in telemetry.BUILDERS

    def set_interval(self, link: Link, msg_id: int, interval_us: int | None) -> None:
        """Stream msg_id every interval_us on this link; None restores the default, -1 stops it."""
        state = self._state(link)
        if interval_us is None:
            interval_us = self._defaults.get(msg_id, -1)
        if interval_us < 0:
            state.intervals_us.pop(msg_id, None)
        else:
            state.intervals_us[msg_id] = interval_us
            state.next_due_us[msg_id] = self.time_us
        state.earliest_due_us = self.time_us

    def send_message(self, link: Link, msg_id: int) -> bool:
        builder = telemetry.BUILDERS.get(msg_id)
        msg = builder(self, self.encoder(link)) if builder else None
        if msg is None:
            return False
        self.send(link, msg)
        return True

    def _stream(self, state: _LinkState) -> None:
        now = self.time_us
        if now < state.earliest_due_us:
            return
        due = state.next_due_us
        for msg_id, interval in state.intervals_us.items():
            if now < due.get(msg_id, 0):
                continue
            due[msg_id] = max(due.get(msg_id, 0) + interval, now)
            msg = telemetry.BUILDERS[msg_id](self, state.encoder)
            if msg is not None:
                self.send(state.link, msg)
        state.earliest_due_us = min(due.get(m, now) for m in state.intervals_us) if state.intervals_us else now + 10**6

    # -- shared frame ----------------------------------------------------------------------------------
    def frame(self) -> LocalTangentPlane | None:
        """The local frame's tangent plane (from GPS_GLOBAL_ORIGIN), None before the origin is set."""
        origin = self.autopilot.origin
        if origin is None:
            return None
        if self._frame is None or self._frame.origin != origin:
            self._frame = LocalTangentPlane(origin)
        return self._frame

    def home_local(self) -> tuple[float, float, float]:
        """Home in the local frame: where the vehicle armed, or the origin before that."""
        home = self.autopilot.commander.home
        return home if home is not None else (0.0, 0.0, 0.0)
