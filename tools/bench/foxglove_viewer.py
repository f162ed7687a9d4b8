"""A viewer on Foxglove's WebSocket protocol, as the Foxglove app is one: a real WebSocket client (websocket-client)
that reads the server's channel advertisements, subscribes to the channels it wants as they appear and decodes the
message data (the protocol's binary opcode 1: subscription id, log time, payload)."""

from __future__ import annotations

import json
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import websocket  # websocket-client, of the test extra

SUBPROTOCOL = "foxglove.sdk.v1"  # the one foxglove-sdk's server takes (foxglove.websocket.v1's successor)
_MESSAGE_DATA = 0x01
_HEAD = struct.Struct("<BIQ")  # opcode, subscription id, log time (ns)


def free_port() -> int:
    """A TCP port nothing on loopback listens on now, for a live view of its own."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Received:
    topic: str
    log_time_ns: int
    data: bytes
    at_s: float  # monotonic, on arrival


@dataclass
class Viewer:
    """Connects to ws://host:port (retrying until `timeout_s`), subscribes to every advertised channel whose topic
    matches `topics` and collects what arrives on a thread of its own until close(). `read` False: it subscribes
    and then reads nothing more (a stalled viewer)."""

    port: int
    topics: str = ".*"
    read: bool = True
    timeout_s: float = 30.0
    channels: dict[int, dict] = field(default_factory=dict)  # advertised: channel id -> its advertisement
    received: list[Received] = field(default_factory=list)
    closed_by_server: bool = False

    def __post_init__(self) -> None:
        self._subscriptions: dict[int, str] = {}  # subscription id -> topic
        self._stop = threading.Event()
        self._ws = self._connect()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _connect(self) -> websocket.WebSocket:
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                ws = websocket.create_connection(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL], timeout=5)
                ws.settimeout(0.2)
                return ws
            except (ConnectionRefusedError, websocket.WebSocketException, OSError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _run(self) -> None:
        pattern = re.compile(self.topics)
        while not self._stop.is_set():
            try:
                frame = self._ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            except (websocket.WebSocketConnectionClosedException, OSError):
                self.closed_by_server = not self._stop.is_set()
                return
            if frame in ("", b""):  # the server closed the connection
                self.closed_by_server = not self._stop.is_set()
                return
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    wanted = []
                    for c in op["channels"]:
                        self.channels[c["id"]] = c
                        if pattern.fullmatch(c["topic"]):
                            sid = len(self._subscriptions) + 1
                            self._subscriptions[sid] = c["topic"]
                            wanted.append({"id": sid, "channelId": c["id"]})
                    if wanted:
                        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
                        if not self.read:
                            self._stall()
                            return
            elif frame and frame[0] == _MESSAGE_DATA:
                _, sid, t_ns = _HEAD.unpack_from(frame)
                self.received.append(Received(self._subscriptions[sid], t_ns, bytes(frame[_HEAD.size :]),
                                              time.monotonic()))  # fmt: skip

    def _stall(self) -> None:
        """Read nothing more, with a small receive buffer, so the server's sends back up at once."""
        self._ws.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        self._stop.wait()

    def by_topic(self) -> dict[str, list[Received]]:
        out: dict[str, list[Received]] = {}
        for r in list(self.received):
            out.setdefault(r.topic, []).append(r)
        return out

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self._ws.close()
