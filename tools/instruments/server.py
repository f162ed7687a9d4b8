"""`mavfleet instruments`: a page of avionics, one panel per vehicle, fed by MAVLink or a log's replay.

    mavfleet instruments                                    # a live fleet's GCS link (udpin 127.0.0.1:14550)
    mavfleet instruments --connect udpin://0.0.0.0:14560    # e.g. behind MAVProxy --out udp:127.0.0.1:14560
    mavfleet instruments --replay fleet.mcap --speed 2      # a recorded flight (mavfleet.logs.replay's schedule)

The server listens on 127.0.0.1 only. GET / is the page (everything inline: no CDN, no internet);
GET /events is a server-sent event stream: every PERIOD_S, the instruments of each vehicle whose
data changed, as SVG drawn here (tools.instruments.gauges), and its flight mode and armed state;
GET /state.json the data behind them.
The page stamps each vehicle's updates with performance.now() in window.mavfleetFrames, so a
browser can measure the rate it really draws at.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import threading
import time
from dataclasses import asdict
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

from pymavlink.dialects.v20 import common as M

from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.tools.instruments.gauges import INSTRUMENTS
from mavfleet.tools.instruments.panel import STALE_S, VehicleTelemetry, status_line

PERIOD_S = 0.04  # 25 Hz: the page's 20 Hz target with room
DEFAULT_CONNECT = "udpin://127.0.0.1:14550"
MAV_COMP_ID_AUTOPILOT1 = 1
GCS_SYSID, GCS_COMPID = 250, 191  # the page is a ground station: MAV_COMP_ID_ONBOARD_COMPUTER-like, not 255


class Fleet:
    """Every vehicle heard from, by sysid, and the SVG of its instruments (redrawn only when its data change)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.vehicles: dict[int, VehicleTelemetry] = {}
        self._drawn: dict[int, tuple[tuple, dict[str, str]]] = {}
        self.messages = 0
        self.bad_frames = 0

    def take(self, msg, now_s: float | None = None) -> None:
        """One MAVLink message from a vehicle's autopilot (others are ignored)."""
        if msg.get_type() == "BAD_DATA":
            self.bad_frames += 1
            return
        if msg.get_srcComponent() != MAV_COMP_ID_AUTOPILOT1:
            return
        with self._lock:
            sysid = msg.get_srcSystem()
            v = self.vehicles.get(sysid) or self.vehicles.setdefault(sysid, VehicleTelemetry(sysid))
            v.take(msg, time.monotonic() if now_s is None else now_s)
            self.messages += 1

    def panels(self, now_s: float) -> dict[int, tuple[tuple, dict[str, str]]]:
        """Each vehicle's (key, {instrument: svg}); the key changes when what it shows does."""
        with self._lock:
            out = {}
            for sysid, v in sorted(self.vehicles.items()):
                state = v.current(now_s)
                key = (v.version, tuple(sorted(k for k, t in v.updated_at.items() if now_s - t < STALE_S)))
                drawn = self._drawn.get(sysid)
                if drawn is None or drawn[0] != key:
                    svgs = {i.name: i.render(state, f"v{sysid}-{i.name}") for i in INSTRUMENTS}
                    svgs["status"] = status_line(state)
                    drawn = self._drawn[sysid] = (key, svgs)
                out[sysid] = drawn
            return out

    def states(self, now_s: float) -> dict[str, dict]:
        with self._lock:
            return {str(k): asdict(v.current(now_s)) for k, v in sorted(self.vehicles.items())}


STREAMS_HZ = {  # what the page draws from, asked of each vehicle as a ground station asks (SET_MESSAGE_INTERVAL)
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 25.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 25.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
}
ASK_AGAIN_S = 10.0  # a request lost on the link, or a rebooted vehicle, is asked again


def feed_from_connection(fleet: Fleet, url: str, stop: threading.Event) -> None:
    """Read a MAVLink connection until stop, asking each vehicle for the streams the page draws from.

    UDP (udpin://HOST:PORT, the usual): one socket that many vehicles send to, each answered at its own
    address; anything else (tcp, serial) goes through mavutil to its one peer."""
    from mavfleet.formation.vehicle_client import mavutil_address

    address = mavutil_address(url)
    if address.startswith(("udpin:", "udp:")):
        _feed_udp(fleet, address.split(":", 1)[1], stop)
        return
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(address, source_system=GCS_SYSID, source_component=GCS_COMPID)
    asked: dict[int, float] = {}
    try:
        while not stop.is_set():
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is not None:
                fleet.take(msg)
                if _due(asked, msg):
                    for frame in _requests(conn.mav, msg.get_srcSystem()):
                        conn.write(frame)
    finally:
        conn.close()


def _feed_udp(fleet: Fleet, where: str, stop: threading.Event) -> None:
    host, _, port = where.rpartition(":")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host or "0.0.0.0", int(port)))
    except OSError as exc:
        sock.close()
        raise OSError(f"udp {where}: cannot listen: {exc.strerror or exc}") from None
    sock.settimeout(0.1)
    parsers: dict[tuple, M.MAVLink] = {}
    packer = M.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    asked: dict[int, float] = {}
    try:
        while not stop.is_set():
            try:
                data, peer = sock.recvfrom(65536)
            except TimeoutError:
                continue
            parser = parsers.get(peer)
            if parser is None:
                parser = parsers[peer] = M.MAVLink(None)
                parser.robust_parsing = True
            try:
                messages = parse_buffer(data, parser)
            except Exception:  # pymavlink raises bare MAVError on some garbage
                fleet.bad_frames += 1
                continue
            for msg in messages:
                fleet.take(msg)
                if msg.get_type() != "BAD_DATA" and _due(asked, msg):
                    for frame in _requests(packer, msg.get_srcSystem()):
                        sock.sendto(frame, peer)
    finally:
        sock.close()


def _due(asked: dict[int, float], msg) -> bool:
    """A vehicle's autopilot heard from that has not been asked for the streams lately."""
    if msg.get_type() != "HEARTBEAT" or msg.get_srcComponent() != MAV_COMP_ID_AUTOPILOT1:
        return False
    now = time.monotonic()
    if now - asked.get(msg.get_srcSystem(), -math.inf) < ASK_AGAIN_S:
        return False
    asked[msg.get_srcSystem()] = now
    return True


def _requests(packer: M.MAVLink, sysid: int) -> list[bytes]:
    frames = []
    for msg_id, hz in STREAMS_HZ.items():
        cmd = packer.command_long_encode(sysid, MAV_COMP_ID_AUTOPILOT1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                         1e6 / hz, 0, 0, 0, 0, 0)  # fmt: skip
        frames.append(cmd.pack(packer))
        packer.seq = (packer.seq + 1) % 256
    return frames


class _Feed:
    """A replay target that parses what it is sent straight into the fleet (no socket in between)."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True

    def write(self, data: bytes) -> None:
        for msg in parse_buffer(data, self.parser):
            self.fleet.take(msg)

    def recv(self) -> bytes:
        return b""


def feed_from_log(fleet: Fleet, path: str, speed: float, stop: threading.Event) -> None:
    """Replay a log's vehicle frames on their recorded schedule (mavfleet.logs.replay), then stop feeding."""
    from mavfleet.logs.export import Selection, recorded_frames
    from mavfleet.logs.replay import replay

    frames, _ = recorded_frames(path, Selection())
    replay(frames, [_Feed(fleet)], speed=speed, stop=stop)


def page_html() -> str:
    return resources.files("mavfleet.tools.instruments").joinpath("page.html").read_text()


def serve(fleet: Fleet, port: int, stop: threading.Event, host: str = "127.0.0.1") -> ThreadingHTTPServer:
    """The HTTP server (started in a thread of its own); stop() ends its event streams."""
    page = page_html().encode()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args) -> None:  # quiet: the terminal is the user's
            pass

        def do_GET(self) -> None:  # noqa: N802 - the name http.server calls
            if self.path == "/":
                self._send(200, "text/html; charset=utf-8", page)
            elif self.path == "/state.json":
                self._send(200, "application/json", json.dumps(fleet.states(time.monotonic())).encode())
            elif self.path == "/events":
                self._events()
            else:
                self._send(404, "text/plain", b"not found")

        def _send(self, code: int, kind: str, body: bytes) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def _events(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            sent: dict[int, tuple] = {}
            with contextlib.suppress(OSError):  # the page went away
                while not stop.is_set():
                    t0 = time.monotonic()
                    changed = {}
                    for sysid, (key, svgs) in fleet.panels(t0).items():
                        if sent.get(sysid) != key:
                            sent[sysid] = key
                            changed[str(sysid)] = svgs
                    if changed:
                        self.wfile.write(b"data: " + json.dumps(changed).encode() + b"\n\n")
                        self.wfile.flush()
                    time.sleep(max(0.0, PERIOD_S - (time.monotonic() - t0)))

    server = ThreadingHTTPServer((host, port), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, name="instruments-http", daemon=True).start()
    return server
