"""The MAVLink events protocol, as PX4 sends it (src/modules/mavlink/mavlink_events.cpp).

Each of PX4's events the autopilot raises goes to every link as an EVENT with the next sequence number (the
first 65525, events::initial_event_sequence, so that it wraps soon) and is kept in a buffer of the last 20.
A receiver that misses one asks for it with REQUEST_EVENT: it is sent again, or, gone from the buffer,
answered RESPONSE_EVENT_ERROR (UNAVAILABLE) with the oldest sequence still there. CURRENT_EVENT_SEQUENCE
goes to every link every 3 s, with the RESET flag while no event has been sent. A ground station reads what
an event says from the metadata (events_metadata) it downloads over MAVLink FTP.
"""

from __future__ import annotations

from collections import deque

from mavfleet.autopilot.events import Px4Event
from mavfleet.autopilot.mavlink import dialect
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.events_metadata import EVENTS
from mavfleet.autopilot.mavlink.links import Link

INITIAL_SEQUENCE = 65535 - 10  # PX4's events::initial_event_sequence
BUFFER_SIZE = 20  # events kept for REQUEST_EVENT (PX4's mavlink events buffer)
CURRENT_SEQUENCE_INTERVAL_US = 3_000_000  # SendProtocol's current_sequence_interval
MAV_COMP_ID_ALL = 0
ARGUMENTS_BYTES = 40  # EVENT's arguments field


class EventsService:
    """Sends the autopilot's PX4 events as EVENT messages and answers REQUEST_EVENT."""

    def __init__(self, ctx: ServiceContext) -> None:
        self.ctx = ctx
        self._latest = (INITIAL_SEQUENCE - 1) & 0xFFFF  # the sequence of the latest event sent
        self._buffer: deque[dialect.EVENT] = deque(maxlen=BUFFER_SIZE)
        self._next_current_us = 0

    def handlers(self) -> dict[str, Handler]:
        return {"REQUEST_EVENT": self._request}

    def send(self, event: Px4Event, time_boot_ms: int) -> None:
        """EVENT on every link; log_levels as events::send packs them, (internal << 4) | external."""
        definition = EVENTS[event.name]
        self._latest = (self._latest + 1) & 0xFFFF
        arguments = definition.pack_arguments(event.arguments).ljust(ARGUMENTS_BYTES, b"\0")
        level = int(event.log_level)
        msg = dialect.EVENT(MAV_COMP_ID_ALL, 0, definition.id, time_boot_ms & 0xFFFFFFFF, self._latest,
                            (level << 4) | level, list(arguments))  # fmt: skip
        self._buffer.append(msg)
        self.ctx.broadcast(msg)

    def update(self) -> None:
        """CURRENT_EVENT_SEQUENCE on every link when its interval has passed."""
        now = self.ctx.time_us
        if now < self._next_current_us:
            return
        self._next_current_us = now + CURRENT_SEQUENCE_INTERVAL_US
        flags = 0 if self._buffer else dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET
        self.ctx.broadcast(dialect.CURRENT_EVENT_SEQUENCE(self._latest, flags))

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
