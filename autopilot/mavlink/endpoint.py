"""One vehicle's MAVLink 2 endpoint: parse what arrives, route it to the service that handles it, stream.

    ep = MavlinkEndpoint(autopilot, sysid=1, links=[UdpLink(...), UdpLink(...)])
    ep.update(time_us)   # each control tick: handle input, send due messages

The endpoint knows only the autopilot and byte links, so sockets and in-memory pipes are
served alike. It owns the links (a parser and an encoder each), the counters and the mission
store, and is the ServiceContext of its services: commands, parameters, missions, offboard,
ping and telemetry. Each service registers the messages it handles; none reaches another
through the endpoint. Malformed frames, MAVLink 1 frames and messages for other systems are
dropped and counted in `stats`; refused commands and setpoints are answered, counted and
reported by STATUSTEXT.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.autopilot import Autopilot
from mavfleet.autopilot.events import Severity
from mavfleet.autopilot.mavlink.commands import CommandService
from mavfleet.autopilot.mavlink.context import EndpointStats, Handler, VehicleView
from mavfleet.autopilot.mavlink.events_metadata import METADATA_FILES
from mavfleet.autopilot.mavlink.events_service import EventsService
from mavfleet.autopilot.mavlink.frames import Payload, PayloadEncoder, pack_frame, split_frames
from mavfleet.autopilot.mavlink.ftp import FtpService
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.mavlink.mission_service import MissionService
from mavfleet.autopilot.mavlink.mission_store import MissionStore
from mavfleet.autopilot.mavlink.offboard import OffboardService
from mavfleet.autopilot.mavlink.param_service import ParamService
from mavfleet.autopilot.mavlink.ping import PingService
from mavfleet.autopilot.mavlink.signing import SigningService, SigningStore, allow_unsigned
from mavfleet.autopilot.mavlink.telemetry import TelemetryService
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.mavlink_frames import INVALID_SIGNATURE

log = logging.getLogger(__name__)
M = mavlink
COMPID_AUTOPILOT = 1
COMMANDS = ("COMMAND_LONG", "COMMAND_INT")


@dataclass
class _LinkState:
    link: Link
    parser: mavlink.MAVLink
    encoder: mavlink.MAVLink
    outbox: list[bytes] | None = None  # a coalescing link's frames of this update, sent together at its end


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
        signing_store: SigningStore | None = None,
        signing_key: bytes | None = None,
        strict_handlers: bool = False,
    ) -> None:
        """`signing_key` (32 bytes) turns MAVLink 2 signing on from boot; `signing_store` keeps the key
        and timestamp across restarts (a key set by SETUP_SIGNING persists there); strict_handlers: an
        exception in a message handler propagates (a developer's mode: the test suite's), instead of being
        answered FAILED and counted."""
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be in [1, 255], got {sysid}")
        self.autopilot = autopilot
        self.sysid = sysid
        self.stats = EndpointStats()
        self.vehicle = VehicleView(autopilot, truth)
        # builds what the services send (frames.PayloadEncoder: pymavlink's x_encode methods); never sends itself
        self.msg = PayloadEncoder(M.MAVLink(None, srcSystem=sysid, srcComponent=COMPID_AUTOPILOT))
        self.time_us = 0
        self.on_frame = on_frame  # recorder hook: ("in"|"out", link, raw bytes)
        self.on_text = on_text  # recorder hook: every STATUSTEXT (severity, text)
        self._links: list[_LinkState] = []
        self._by_link: dict[Link, _LinkState] = {}  # the same, by link (every frame sent looks its link up)
        self._updating = False  # in update(): a coalescing link's frames wait in its outbox
        self._signing_key: bytes | None = None
        self._signing_timestamp = 0
        self._next_signing_tick_us = 0
        self._statustext_id = 0
        self.strict = strict_handlers
        self.missions = MissionStore(autopilot.commander)
        mission_service = MissionService(self, autopilot.commander, self.missions)
        self.telemetry = TelemetryService(self, mission_service.builders(), rates_hz)
        self.params = ParamService(self, autopilot.params)
        self.events = EventsService(self)
        self.commands = CommandService(self, autopilot.commander, self.missions, self.telemetry, self.events)
        self.signing = SigningService(self, signing_store or SigningStore(None), signing_key)
        self.ftp = FtpService(self, METADATA_FILES)
        services = [
            self.signing,
            self.commands,
            self.params,
            mission_service,
            OffboardService(self, autopilot.set_offboard),
            PingService(self),
            self.telemetry,
            self.events,
            self.ftp,
        ]
        self._routes: dict[str, Handler] = {}
        for service in services:
            for name, handler in service.handlers().items():
                if name in self._routes:
                    raise ValueError(f"two services handle {name}")
                self._routes[name] = handler
        self._mission_service = mission_service
        for link in links:
            self.add_link(link)

    # -- links ----------------------------------------------------------------------------------
    def add_link(self, link: Link) -> None:
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        encoder = M.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPID_AUTOPILOT)
        state = _LinkState(link, parser, encoder, [] if link.coalesce else None)
        self._links.append(state)
        self._by_link[link] = state
        self._configure_signing(state, len(self._links) - 1)
        self.telemetry.add_link(link)

    def apply_signing(self, key: bytes | None, timestamp: int) -> None:
        """Sign and check every link with `key` from `timestamp` on (None: signing off)."""
        self._signing_key, self._signing_timestamp = key, timestamp
        for i, state in enumerate(self._links):
            self._configure_signing(state, i)

    def _configure_signing(self, state: _LinkState, link_id: int) -> None:
        signing = M.MAVLinkSigning()  # one per link, shared by its parser and encoder (pymavlink's own model)
        if self._signing_key is not None:
            signing.secret_key = self._signing_key
            signing.timestamp = self._signing_timestamp
            signing.link_id = link_id
            signing.sign_outgoing = True
            signing.allow_unsigned_callback = allow_unsigned
        state.parser.signing = state.encoder.signing = signing

    @property
    def links(self) -> list[Link]:
        return [s.link for s in self._links]

    def _state(self, link: Link) -> _LinkState:
        state = self._by_link.get(link)
        if state is None:
            raise KeyError(link.name)
        return state

    # -- the loop ----------------------------------------------------------------------------------
    def update(self, time_us: int) -> None:
        """Handle everything received, then send what is due at this simulation time. A coalescing link
        (links.UdpLink) is handed the update's frames together at its end, to pack into few datagrams."""
        self.time_us = time_us
        self._updating = True
        try:
            self._update()
        finally:
            self._updating = False
            for state in self._links:
                if state.outbox:
                    state.link.send_frames(state.outbox)
                    state.outbox.clear()

    def _update(self) -> None:
        time_us = self.time_us
        for state in self._links:
            if state.link.readable:  # False: a fleet worker's poller saw nothing arrive on it
                for data in state.link.receive():
                    self._receive(state, data)
        # what a service has to send; on most ticks of a flight only the telemetry has something, so the
        # others are asked only when they do
        if self.params.pending:
            self.params.update()
        self._mission_service.update()
        if self.autopilot.commander.events:
            self._send_events()
        self.events.update()
        if self.ftp.pending:
            self.ftp.update()
        self.telemetry.update()
        if self._signing_key is not None and time_us >= self._next_signing_tick_us:
            self._next_signing_tick_us = time_us + 1_000_000
            for state in self._links:
                self.signing.keep_time(state.encoder.signing)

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
            messages = parse_buffer(data, state.parser)
        except Exception:  # pymavlink raises bare MAVError on some garbage
            self.stats.bad_frames += 1
            return
        if state.link.datagrams:
            self._discard_partial(state.parser)
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                if getattr(msg, "reason", "") == INVALID_SIGNATURE:
                    self.stats.bad_signature += 1  # unsigned, wrongly signed or replayed: dropped
                else:
                    self.stats.bad_frames += 1
                continue
            if msg.get_msgbuf()[:1] == b"\xfe":
                self.stats.mavlink1_frames += 1
                continue
            self.stats.frames_in += 1
            if not self._for_us(msg):
                self.stats.other_target += 1
                continue
            handler = self._routes.get(msg.get_type())
            if handler is None:
                continue
            try:
                handler(state.link, msg)
            except Exception:  # a handler bug must not take the vehicle down, but must not pass unseen
                if self.strict:
                    raise
                self._handler_failed(state.link, msg)

    def _handler_failed(self, link: Link, msg: mavlink.MAVLink_message) -> None:
        """Count it, say it, and answer a command with FAILED (the sender must not wait for an ACK)."""
        log.exception("sysid %d: error handling %s", self.sysid, msg.get_type())
        self.stats.handler_errors += 1
        if msg.get_type() in COMMANDS:
            self.send(link, self.msg.command_ack_encode(
                msg.command, M.MAV_RESULT_FAILED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip
        self.statustext(Severity.ERROR, f"Internal error handling {msg.get_type()}")

    def _discard_partial(self, parser: mavlink.MAVLink) -> None:
        """A datagram holds whole frames: bytes left over are a truncated frame, not a prefix."""
        if len(parser.buf) > parser.buf_index:
            self.stats.bad_frames += 1
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        parser.have_prefix_error = False

    def _for_us(self, msg: mavlink.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and component in (0, COMPID_AUTOPILOT)

    # -- the service context -------------------------------------------------------------------------
    def send(self, link: Link, msg: mavlink.MAVLink_message | Payload) -> None:
        self.send_all(link, (msg,))

    def send_all(self, link: Link, msgs: Sequence[mavlink.MAVLink_message | Payload]) -> None:
        """Pack each on the link's own encoder (frames.pack_frame: pymavlink's bytes, faster) and advance its
        sequence number, as MAVLink.send() does (pack() alone leaves it at 0, and a GCS then counts every
        frame lost); the link's state is looked up once (a tick's telemetry). Sent in update() on a coalescing
        link, the frames wait for the update's end (update)."""
        state = self._state(link)
        encoder = state.encoder
        frames = []
        for msg in msgs:
            frames.append(pack_frame(msg, encoder))
            encoder.seq = (encoder.seq + 1) % 256
        if self._updating and state.outbox is not None:
            state.outbox.extend(frames)
        else:
            for data in frames:
                link.send(data)
        self.stats.frames_out += len(frames)
        if self.on_frame is not None:
            for data in frames:
                self.on_frame("out", link, data)

    def encoder(self, link: Link) -> mavlink.MAVLink:
        return self._state(link).encoder

    def send_packed(self, link: Link, data: bytes, frames: int) -> None:
        """As send_all sends its frames. On a coalescing link in update(), unrecorded and unsigned, the frames go
        as they are, one run under a datagram (stream_packer.FRAMES_CAPACITY); else frame by frame, each signed
        by pymavlink on a signing link (what it signs is its own pack of the frame's message)."""
        state = self._state(link)
        signing = state.encoder.signing.sign_outgoing
        self.stats.frames_out += frames
        if self._updating and state.outbox is not None and not signing and self.on_frame is None:
            state.outbox.append(data)
            return
        each = split_frames(data)
        if signing:
            each = [_signed(state.encoder, frame) for frame in each]
        if self._updating and state.outbox is not None:
            state.outbox.extend(each)
        else:
            for frame in each:
                link.send(frame)
        if self.on_frame is not None:
            for frame in each:
                self.on_frame("out", link, frame)

    def broadcast(self, msg: mavlink.MAVLink_message | Payload) -> None:
        for state in self._links:
            self.send(state.link, msg)

    def statustext(self, severity: Severity, text: str, is_event: bool = False) -> None:
        """Send text to every link (chunked to 50 characters as the message requires). `is_event`: the text also
        goes as an event, and ends with a tab on the wire, as PX4's do (mavlink_log_info(..., "Armed by %s\\t")),
        for a ground station that shows the event to leave the text out."""
        log.info("sysid %d: %s", self.sysid, text)
        if self.on_text is not None:
            self.on_text(int(severity), text)
        self._statustext_id = (self._statustext_id + 1) % 65536 or 1
        raw = (text + "\t" if is_event else text).encode("utf-8", "replace")
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)] or [b""]
        text_id = self._statustext_id if len(chunks) > 1 else 0
        for state in self._links:
            for seq, chunk in enumerate(chunks):
                self.send(state.link, self.msg.statustext_encode(int(severity), chunk, text_id, seq))

    def refuse(self, text: str) -> None:
        self.stats.refused += 1
        self.statustext(Severity.WARNING, text)

    def refused(self) -> None:
        self.stats.refused += 1

    def _send_events(self) -> None:
        """Each event as STATUSTEXT, and as PX4's event if it is one."""
        for event in self.autopilot.drain_events():
            if event.px4 is not None:
                self.events.send(event.px4, event.time_us // 1000)
            if not event.internal:
                self.statustext(event.severity, event.text, is_event=event.px4 is not None)
            elif self.on_text is not None:
                self.on_text(int(event.severity), event.text)


_unsigned = M.MAVLink(None)  # reads the compiled streams' frames back for a signing link


def _signed(encoder: mavlink.MAVLink, frame: bytes) -> bytes:
    """The unsigned frame's message packed and signed by the link's encoder, with the frame's sequence number."""
    after = encoder.seq
    encoder.seq = frame[4]
    try:
        return _unsigned.decode(bytearray(frame)).pack(encoder)
    finally:
        encoder.seq = after
