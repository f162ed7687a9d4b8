"""The MAVLink events protocol, as PX4 sends it (src/modules/mavlink/mavlink_events.cpp).

Each of PX4's events the autopilot raises goes to every link as an EVENT with the next sequence number (the
first 65525, events::initial_event_sequence, so that it wraps soon) and is kept in a buffer of the last 20.
A receiver that misses one asks for it with REQUEST_EVENT: it is sent again, or, gone from the buffer,
answered RESPONSE_EVENT_ERROR (UNAVAILABLE) with the oldest sequence still there. CURRENT_EVENT_SEQUENCE
goes to every link every 3 s, with the RESET flag while no event has been sent, and with it before the first
event (PX4 sends the reset carrying the first event's sequence, which a libevents receiver then takes for one
it has seen; here it carries the one before). The health and arming-check
report (arming_report) goes as PX4's commander sends it, a run of events. A ground station reads what an event
says from the metadata (events_metadata) it downloads over MAVLink FTP.
"""

from __future__ import annotations

from collections import deque

from mavfleet.autopilot.arming_report import ArmingReport, arming_report
from mavfleet.autopilot.events import EventLogLevel, Px4Event
from mavfleet.autopilot.mavlink import dialect
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.events_metadata import EVENTS
from mavfleet.autopilot.mavlink.links import Link

INITIAL_SEQUENCE = 65535 - 10  # PX4's events::initial_event_sequence
BUFFER_SIZE = 20  # events kept for REQUEST_EVENT (PX4's mavlink events buffer)
CURRENT_SEQUENCE_INTERVAL_US = 3_000_000  # SendProtocol's current_sequence_interval
MAV_COMP_ID_ALL = 0
ARGUMENTS_BYTES = 40  # EVENT's arguments field
CHECK_INTERVAL_US = 500_000  # how often the health and arming checks run
MIN_REPORT_INTERVAL_US = 2_000_000  # their report at most this often unless asked (Report's min_reporting_interval)


class EventsService:
    """Sends the autopilot's PX4 events as EVENT messages and answers REQUEST_EVENT."""

    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx
        self._latest = (INITIAL_SEQUENCE - 1) & 0xFFFF  # the sequence of the latest event sent
        self._buffer: deque[dialect.EVENT] = deque(maxlen=BUFFER_SIZE)
        self._next_current_us = 0
        self._next_check_us = 0
        self._reported: ArmingReport | None = None  # the last health and arming-check report sent
        self._reported_us = -MIN_REPORT_INTERVAL_US
        self._unreported = False  # a change came within the minimum interval and is still to be sent

    def handlers(self) -> dict[str, Handler]:
        return {"REQUEST_EVENT": self._request}

    def send(self, event: Px4Event, time_boot_ms: int) -> None:
        """EVENT on every link; log_levels as events::send packs them, (internal << 4) | external."""
        definition = EVENTS[event.name]
        if not self._buffer:  # the first event: the sequence is reset first (SendProtocol::update's _first_event)
            self.ctx.broadcast(
                dialect.CURRENT_EVENT_SEQUENCE(self._latest, dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET)
            )
        self._latest = (self._latest + 1) & 0xFFFF
        arguments = definition.pack_arguments(event.arguments).ljust(ARGUMENTS_BYTES, b"\0")
        level = int(event.log_level)
        internal = level if event.internal_log_level is None else int(event.internal_log_level)
        msg = dialect.EVENT(MAV_COMP_ID_ALL, 0, definition.id, time_boot_ms & 0xFFFFFFFF, self._latest,
                            (internal << 4) | level, list(arguments))  # fmt: skip
        self._buffer.append(msg)
        self.ctx.broadcast(msg)

    def update(self) -> None:
        """The checks, and their report when it changed; CURRENT_EVENT_SEQUENCE when its interval has passed."""
        now = self.ctx.time_us
        if now >= self._next_check_us:
            self._next_check_us = now + CHECK_INTERVAL_US
            self.report_checks()
        if now < self._next_current_us:
            return
        self._next_current_us = now + CURRENT_SEQUENCE_INTERVAL_US
        flags = 0 if self._buffer else dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
        self.ctx.broadcast(dialect.CURRENT_EVENT_SEQUENCE(self._latest, flags))

    def report_checks(self, force: bool = False) -> None:
        """The health and arming-check report as PX4's Report::report sends it: the arming summary, each failing
        check, the health summary; when it differs from the last one sent, at most every 2 s, or now if forced
        (MAV_CMD_RUN_PREARM_CHECKS)."""
        now = self.ctx.time_us
        report = arming_report(self.ctx.vehicle.commander.arming_state())
        differs = self._unreported or report != self._reported
        if now - self._reported_us < MIN_REPORT_INTERVAL_US and not force:
            self._unreported = differs
            return
        if not (differs or force):
            return
        self._reported, self._reported_us, self._unreported = report, now, False
        ms = self.ctx.time_boot_ms
        self.send(
            Px4Event(
                "commander_arming_check_summary",
                (0, report.error, report.warning, report.can_arm, report.can_run),
                EventLogLevel.PROTOCOL,
            ),
            ms,
        )
        for check in report.checks:
            self.send(Px4Event(check.event, (check.modes, int(check.component)), check.log_level), ms)
        self.send(Px4Event("commander_health_summary", (0, report.present, 0, 0), EventLogLevel.PROTOCOL), ms)

    def _request(self, link: Link, msg) -> None:
        """SendProtocol::handle_request_event: each sequence from first to last, sent again or refused."""
        end = (msg.last_sequence + 1) & 0xFFFF
        sequence = msg.first_sequence
        for _ in range(BUFFER_SIZE + 1):  # a range longer than the buffer can only hold missing events after it
            if sequence == end:
                return
            kept = next((e for e in self._buffer if e.sequence == sequence), None)
            if kept is not None:
                self.ctx.send(link, kept)
            else:
                refusal = dialect.RESPONSE_EVENT_ERROR(msg.get_srcSystem(), msg.get_srcComponent(), sequence,
                                                       self._oldest_after(sequence),
                                                       dialect.MAV_EVENT_ERROR_REASON_UNAVAILABLE)  # fmt: skip
                self.ctx.send(link, refusal)
            sequence = (sequence + 1) & 0xFFFF

    def _oldest_after(self, sequence: int) -> int:
        """EventBuffer::get_oldest_sequence_after: the kept event nearest after sequence (wrapping), else the
        latest."""
        best, best_diff = self._latest, 0xFFFF
        for e in self._buffer:
            diff = (e.sequence - sequence) & 0xFFFF
            if e.sequence != sequence and diff < best_diff:
                best, best_diff = e.sequence, diff
        return best
