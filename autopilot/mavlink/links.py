"""Byte links a MAVLink endpoint talks over: UDP, TCP server, in-memory.

A link moves opaque bytes: `receive()` returns what arrived since the last call (a list of
datagrams or stream chunks), `send(data)` sends one frame, `send_frames(frames)` several in order
(a UDP link packs them into few datagrams). Addresses are (host, port).
"""

from __future__ import annotations

import errno
import select
import socket
import time
from collections import deque

TCP_CLIENT_BUFFER_BYTES = 256 * 1024  # a client this far behind loses its newest frames
# While a TCP server link has a client, another is looked for this often (wall s), not on every read: a lockstep
# simulator port is read thousands of times a second while it waits for controls, each failed accept() a system call
ACCEPT_PERIOD_S = 0.05
MAX_DATAGRAM_BYTES = 1472  # the UDP payload of one Ethernet frame (1500 - 20 IPv4 - 8 UDP): not fragmented there


class LinkError(OSError):
    """A link could not be opened; the message names the address and port."""


def _bound(kind: int, local: tuple[str, int], name: str) -> socket.socket:
    """A socket bound to local; a port in use raises LinkError naming it."""
    proto = "TCP" if kind == socket.SOCK_STREAM else "UDP"
    sock = socket.socket(socket.AF_INET, kind)
    if kind == socket.SOCK_STREAM:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(local)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(exc.errno, f"{name}: {proto} port {local[1]} on {local[0]} is already in use") from None
        raise LinkError(exc.errno, f"{name}: cannot bind {proto} {local[0]}:{local[1]}: {exc.strerror}") from None
    return sock


class Link:
    name = "link"
    datagrams = True  # each receive() item holds whole frames (UDP); False for byte streams (TCP)
    readable = True  # False only while a ReadinessPoller watches the link and saw nothing arrive (UdpLink)
    coalesce = False  # True: an endpoint hands it a tick's frames together, to send_frames (UdpLink)
    streams: dict[int, float] | None = None  # its default streams, msg id -> Hz (stream_sets); None: PX4's normal

    def receive(self) -> list[bytes]:
        raise NotImplementedError

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def send_frames(self, frames: list[bytes]) -> None:
        """Send whole frames in their order."""
        for data in frames:
            self.send(data)

    def close(self) -> None:
        pass


class UdpLink(Link):
    """UDP: bound to a local port, sending to a fixed remote (PX4 SITL's -u/-o ports).

    Replies go to the remote given; if `follow_sender` is set the remote becomes the source
    of the last datagram received (how a GCS on another port is answered).

    With `coalesce` (the default) the frames an endpoint sends in one tick share datagrams of whole frames,
    up to MAX_DATAGRAM_BYTES each, as ArduPilot, MAVProxy and mavlink-router send them and as every MAVLink
    parser reads them (a byte stream: pymavlink, MAVSDK's mavlink_receiver, QGroundControl). Each datagram
    costs a system call, 2-5 us on loopback, and a vehicle's streams fall due together: 3.7 frames a
    datagram on the default streams. Without it each frame is a datagram of its own, as PX4 sends them
    (src/modules/mavlink/mavlink_main.cpp, Mavlink::send_bytes: its buffer holds one frame).
    """

    def __init__(
        self,
        local: tuple[str, int],
        remote: tuple[str, int],
        name: str = "udp",
        follow_sender: bool = False,
        coalesce: bool = True,
    ):
        self.name = name
        self.coalesce = coalesce
        self.local = local
        self.remote = remote
        self.follow_sender = follow_sender
        self._sock = _bound(socket.SOCK_DGRAM, local, name)
        self._sock.setblocking(False)
        self.gated = False  # a ReadinessPoller watches the socket: receive() reads only when it saw data
        self.readable = True

    def receive(self) -> list[bytes]:
        if self.gated:
            if not self.readable:
                return _NOTHING
            self.readable = False
        out = []
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # ICMP from an earlier send to a closed port
                continue
            if self.follow_sender:
                self.remote = addr
            out.append(data)

    def send(self, data: bytes) -> None:
        try:  # noqa: SIM105 - contextlib.suppress costs a context manager on every frame
            self._sock.sendto(data, self.remote)
        except (BlockingIOError, ConnectionRefusedError, InterruptedError):
            pass  # nobody listening yet, or a full buffer: MAVLink tolerates loss

    def send_frames(self, frames: list[bytes]) -> None:
        """The frames in order, in as few datagrams of whole frames as MAX_DATAGRAM_BYTES allows (a frame is
        at most 280 bytes)."""
        batch: list[bytes] = []
        size = 0
        for data in frames:
            if size + len(data) > MAX_DATAGRAM_BYTES and batch:
                self.send(b"".join(batch))
                batch, size = [], 0
            batch.append(data)
            size += len(data)
        if batch:
            self.send(b"".join(batch))  # one frame: join returns it, uncopied

    def close(self) -> None:
        self._sock.close()

    def fileno(self) -> int:
        return self._sock.fileno()


_NOTHING: list[bytes] = []


class ReadinessPoller:
    """One epoll for many UDP links (a fleet worker's): poll() marks the links with data waiting, and
    their receive() reads only then, so a tick costs one system call instead of a failed recvfrom per link."""

    def __init__(self, links: list[UdpLink]) -> None:
        self._epoll = select.epoll()
        self._by_fd: dict[int, UdpLink] = {}
        for link in links:
            self._epoll.register(link.fileno(), select.EPOLLIN | select.EPOLLERR)
            self._by_fd[link.fileno()] = link
            link.gated = True

    def poll(self) -> None:
        for fd, _events in self._epoll.poll(0):
            self._by_fd[fd].readable = True

    def close(self) -> None:
        for link in self._by_fd.values():
            link.gated = False
        self._epoll.close()


class _TcpClient:
    """One connected client and the frames not yet written to it (a slow reader is never sent half a frame)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.pending: deque[memoryview] = deque()
        self.pending_bytes = 0
        self.dropped_frames = 0

    def queue(self, data: bytes) -> None:
        while self.pending_bytes + len(data) > TCP_CLIENT_BUFFER_BYTES and len(self.pending) > 1:
            dropped = self.pending.pop()  # the newest not yet started: the first may be half written
            self.pending_bytes -= len(dropped)
            self.dropped_frames += 1
        if self.pending_bytes + len(data) > TCP_CLIENT_BUFFER_BYTES:
            self.dropped_frames += 1
            return
        self.pending.append(memoryview(data))
        self.pending_bytes += len(data)

    def flush(self) -> None:
        """Write what the socket takes now; raises OSError when the client is gone."""
        while self.pending:
            head = self.pending[0]
            try:
                n = self.sock.send(head)
            except (BlockingIOError, InterruptedError):
                return
            self.pending_bytes -= n
            if n == len(head):
                self.pending.popleft()
            else:
                self.pending[0] = head[n:]
                return


class TcpServerLink(Link):
    """TCP server (MAVLink `tcpin`): every connected client gets every frame.

    Writes never block: what a client's socket does not take now waits in its queue, up to
    TCP_CLIENT_BUFFER_BYTES, beyond which the newest whole frames are dropped (and counted), so a
    slow client loses frames, never a part of one.
    """

    datagrams = False

    def __init__(self, local: tuple[str, int], name: str = "tcp") -> None:
        self.name = name
        self.local = local
        self._server = _bound(socket.SOCK_STREAM, local, name)
        self._server.listen(socket.SOMAXCONN)  # a burst of quick connections queues, not retransmits SYNs
        self._server.setblocking(False)
        self._clients: list[_TcpClient] = []
        self._next_accept_s = 0.0  # time.monotonic() from which another client is accepted

    @property
    def dropped_frames(self) -> int:
        return sum(c.dropped_frames for c in self._clients)

    def receive(self) -> list[bytes]:
        now = time.monotonic()
        if not self._clients or now >= self._next_accept_s:
            self._next_accept_s = now + ACCEPT_PERIOD_S
            self._accept()
        out = []
        for client in list(self._clients):
            try:
                client.flush()  # what waited since the last send
            except OSError:
                self._drop(client)
                continue
            while True:
                try:
                    data = client.sock.recv(65535)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:
                    self._drop(client)
                    break
                out.append(data)
        return out

    def send(self, data: bytes) -> None:
        for client in list(self._clients):
            client.queue(data)
            try:
                client.flush()
            except OSError:
                self._drop(client)

    def sockets(self) -> list[socket.socket]:
        """The listening socket and every client's, for select()."""
        return [self._server, *(c.sock for c in self._clients)]

    def _accept(self) -> None:
        while True:
            try:
                sock, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients.append(_TcpClient(sock))

    def _drop(self, client: _TcpClient) -> None:
        self._clients.remove(client)
        client.sock.close()

    def close(self) -> None:
        for client in self._clients:
            client.sock.close()
        self._server.close()


class MemoryLink(Link):
    """One end of an in-memory pipe carrying the same bytes a socket would (lockstep runs)."""

    def __init__(self, name: str = "memory") -> None:
        self.name = name
        self.inbox: deque[bytes] = deque()
        self.peer: MemoryLink | None = None

    @classmethod
    def pair(cls, a: str = "a", b: str = "b") -> tuple[MemoryLink, MemoryLink]:
        x, y = cls(a), cls(b)
        x.peer, y.peer = y, x
        return x, y

    def receive(self) -> list[bytes]:
        out = list(self.inbox)
        self.inbox.clear()
        return out

    def send(self, data: bytes) -> None:
        if self.peer is not None:
            self.peer.inbox.append(data)
