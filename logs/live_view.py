"""The live view: what a recording would hold, served while the fleet flies over Foxglove's WebSocket protocol.

    view = LiveView(LiveViewSettings(port=8765))
    view.advertise(channel_id, "/vehicle1/state", "protobuf", "mavfleet.VehicleState")
    view.publish(channel_id, log_time_ns, data)
    view.close()

The server is foxglove-sdk's (`foxglove.start_server`), the protocol the Foxglove app opens as "Foxglove WebSocket"
at ws://HOST:PORT. Its channels are the recorder's (logs.recorder: the same topics, encodings and schemas, the same
log times: simulation time since boot), so a layout made for a recording shows the live fleet too.

A message goes to the server only while a viewer subscribes to its channel, in bursts of BURST_S of wall time (one
handed over alone wakes the server's sending thread each time, which cost a lockstep run a third more wall time
than the bursts do); foxglove-sdk queues it for each viewer
(up to `backlog` messages, then it drops that viewer's oldest, and disconnects a viewer whose control messages back
up), so a slow or vanished viewer costs the flight nothing. `stats` counts what was published and what arrived on
channels nobody watched; foxglove-sdk 0.30 does not report how many of a slow viewer's messages it dropped.
"""

from __future__ import annotations

import contextlib
import socket
import time
from dataclasses import dataclass

import zstandard

from mavfleet.logs.mcap_chunks import FinishedChunk, chunk_messages

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765  # Foxglove's WebSocket default
# a live fleet's workers hand their chunks to the recording process this often (log time) while a view is served:
# what a viewer sees of them is at most this late (a recording alone hands them on each second)
LIVE_FLUSH_PERIOD_NS = 100_000_000
BURST_S = 0.02  # wall seconds of messages handed to the server together (a viewer sees them this much later)
CLOSE_GRACE_S = 0.25  # wall seconds the server has to send the last messages to its viewers before it stops


def live_view_line(address: str) -> str:
    """What a command says of its live view: where, and how the Foxglove app opens it."""
    return (f"live view on ws://{address} (Foxglove: Open connection, Foxglove WebSocket; the channels a --record "
            "would hold, while the fleet flies)")  # fmt: skip


class LiveViewError(ValueError):
    """The live view cannot be served (its address is malformed or in use): one line naming it."""


@dataclass(frozen=True, slots=True)
class LiveViewSettings:
    """Where the live view listens and how much it keeps for a slow viewer."""

    host: str = DEFAULT_HOST  # the address the WebSocket server binds
    port: int = DEFAULT_PORT  # its TCP port; 0 takes a free one (LiveView.port says which)
    backlog: int = 1024  # messages foxglove-sdk queues per viewer before it drops that viewer's oldest

    @classmethod
    def parse(cls, text: str) -> LiveViewSettings:
        """--foxglove's value: HOST:PORT, :PORT or PORT (the host 127.0.0.1)."""
        host, sep, port = text.rpartition(":")
        if not sep:
            host, port = "", text
        try:
            number = int(port)
            if not 0 <= number <= 65535:
                raise ValueError
        except ValueError:
            raise LiveViewError(f"--foxglove {text}: expected HOST:PORT like 127.0.0.1:8765") from None
        return cls(host or DEFAULT_HOST, number)

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def check_free(self) -> None:
        """Raise LiveViewError when the port cannot be bound (in use, or the host is not this machine's): before a
        fleet starts, so the flight never begins without the view the user asked for."""
        if self.port == 0:
            return
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((self.host, self.port))
            except OSError as exc:
                raise LiveViewError(f"--foxglove {self.address}: cannot listen there: {exc.strerror or exc}") from None


@dataclass(slots=True)
class LiveViewStats:
    published: int = 0  # messages handed to the server for at least one subscribed viewer
    unwatched: int = 0  # messages on channels no viewer subscribed to (not sent)

    def line(self) -> str:
        return (f"live view: {self.published} messages sent to its viewers, {self.unwatched} on channels none "
                "watched")  # fmt: skip


class _Listener:
    """foxglove-sdk's server listener: which of the view's channels have a subscriber, kept in `watched`."""

    def __init__(self, view: LiveView) -> None:
        self._view = view
        self._subscribers: dict[int, set[int]] = {}  # foxglove channel id -> client ids

    def on_subscribe(self, client, channel) -> None:
        self._subscribers.setdefault(channel.id, set()).add(client.id)
        self._view._watch(channel.id, True)

    def on_unsubscribe(self, client, channel) -> None:
        clients = self._subscribers.get(channel.id, set())
        clients.discard(client.id)
        if not clients:
            self._view._watch(channel.id, False)


class LiveView:
    """A Foxglove WebSocket server carrying the recorder's channels (see the module's docstring)."""

    def __init__(self, settings: LiveViewSettings, name: str = "mavfleet") -> None:
        import foxglove

        self.settings = settings
        self.stats = LiveViewStats()
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._channels: dict[int, object] = {}  # our channel id -> foxglove Channel
        self._ours: dict[int, int] = {}  # foxglove channel id -> our channel id
        self._watched: dict[int, object] = {}  # our channel id -> its foxglove channel's log, while subscribed
        self._decompressor = zstandard.ZstdDecompressor()
        self._held: list[tuple] = []  # (log, data, log time ns) not yet handed to the server
        self._burst_at = time.monotonic()
        settings.check_free()
        try:
            self._server = foxglove.start_server(name=name, host=settings.host, port=settings.port,
                                                 context=self._context, server_listener=_Listener(self),
                                                 message_backlog_size=settings.backlog)  # fmt: skip
        except RuntimeError as exc:
            raise LiveViewError(f"--foxglove {settings.address}: cannot serve there: {exc}") from None

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{self.settings.host}:{self.port}"

    def _watch(self, foxglove_id: int, on: bool) -> None:
        ours = self._ours.get(foxglove_id)
        if ours is None:
            return
        if on:
            self._watched[ours] = self._channels[ours].base.log
        else:
            self._watched.pop(ours, None)

    def advertise(self, channel_id: int, topic: str, encoding: str, schema: tuple[str, str, bytes] | None) -> None:
        """Offer a channel to viewers: `schema` is (name, encoding, data) as in the MCAP file, or None."""
        if channel_id in self._channels:
            return
        fg = self._foxglove
        definition = fg.Schema(name=schema[0], encoding=schema[1], data=schema[2]) if schema else None
        if definition is None and encoding == "json":
            channel = fg.Channel(topic, context=self._context)  # schemaless JSON
        else:
            definition = definition or fg.Schema(name=encoding, encoding="", data=b"")
            channel = fg.Channel(topic, schema=definition, message_encoding=encoding, context=self._context)
        self._channels[channel_id] = channel
        self._ours[channel.id()] = channel_id

    def publish(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        """One message on an advertised channel, if a viewer watches it: held with the others of the last
        BURST_S of wall time and handed to the server together (a message handed alone wakes its sending thread
        each time, which costs the flight more than the message)."""
        log = self._watched.get(channel_id)
        if log is None:
            self.stats.unwatched += 1
            return
        self._held.append((log, data, log_time_ns))
        now = time.monotonic()
        if now - self._burst_at >= BURST_S:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Hand the held messages to the server."""
        held, self._held = self._held, []
        for log, data, log_time_ns in held:
            log(data, log_time_ns)
        self.stats.published += len(held)
        self._burst_at = time.monotonic() if now is None else now

    def publish_chunk(self, chunk: FinishedChunk, schema_of) -> None:
        """Every channel and message of a finished MCAP chunk (a fleet worker's), in its order; `schema_of(id)`
        gives a channel's schema (name, encoding, data) or None."""
        for c in chunk.channels:
            self.advertise(c.id, c.topic, c.message_encoding, schema_of(c.schema_id))
        if not self._watched:
            self.stats.unwatched += sum(chunk.counts.values())
            return
        for channel_id, log_time_ns, data in chunk_messages(chunk, self._decompressor):
            self.publish(channel_id, log_time_ns, data)

    def close(self) -> None:
        """Hand on what is held and stop the server, after CLOSE_GRACE_S for it to send that to its viewers."""
        self.flush()
        if self._watched:
            time.sleep(CLOSE_GRACE_S)
        with contextlib.suppress(RuntimeError):
            self._server.stop()
