"""Send a log's MAVLink frames again, on their recorded schedule: a recorded fleet flies again in a GCS.

    frames, report = recorded_frames("fleet.mcap", Selection())
    targets = open_targets(["udpout:127.0.0.1:14550"])
    stats = replay(frames, targets, speed=10.0)

Like pymavlink's mavplayback.py, but for every vehicle of a fleet at once, each under its own
sysid as recorded. Pacing follows log time: frame k goes at start + (t_k - t_0) / speed on the
monotonic clock, whatever the time spent sending; speed 0 sends as fast as possible.

A replay is not a vehicle: it never answers. What arrives on the targets (commands, parameter
requests, heartbeats) is read and dropped, only so that a tcpin target can accept its client and a
udpin target can learn where to send.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mavfleet.logs.export import ExportError, TimedFrame
from mavfleet.logs.frame_decoder import parse_buffer
from mavfleet.logs.mavlink_frames import signing_timestamp_now
from mavfleet.logs.spec_checks import Setting as S

POLL_PERIOD_S = 0.05  # how often targets are read (to accept TCP clients, learn UDP peers)
SPIN_S = 0.002  # the last stretch before a frame is due is spun, not slept: sleep() overshoots


@dataclass
class ReplayStats:
    frames: int = 0
    passes: int = 0
    stopped_at_s: float | None = None  # log time of the last frame sent
    start_wall_s: float = 0.0  # monotonic time of the first pass's first frame
    lateness_s: list[float] = field(default_factory=list)  # send time minus schedule, every frame

    def lateness_p99_ms(self) -> float:
        return float(np.percentile(self.lateness_s, 99) * 1e3) if self.lateness_s else 0.0


def open_targets(urls: list[str]) -> list:
    """mavutil connections for each URL (udpout:, udpin:, tcpin:, tcp:), or an ExportError naming the URL."""
    from pymavlink import mavutil

    targets = []
    for url in urls:
        kind = url.split(":", 1)[0]
        if kind not in ("udpout", "udpin", "udp", "tcpin", "tcp"):
            raise ExportError(
                S("urls"), f" {url}: give udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT or tcp:HOST:PORT"
            )
        try:
            _resolve(url)
            conn = mavutil.mavlink_connection(url, source_system=255, autoreconnect=False)
        except OSError as exc:
            for t in targets:
                t.close()
            reason = "port in use" if getattr(exc, "errno", None) == 98 else exc.strerror or str(exc)
            raise ExportError(S("urls"), f" {url}: cannot open it: {reason}") from None
        targets.append(conn)
    return targets


RESOLVE_TIMEOUT_S = 5.0  # a host name that does not resolve within this fails the replay, naming it


def _resolve(url: str) -> None:
    """The URL's host resolved within RESOLVE_TIMEOUT_S, else OSError saying so (mavutil would send to a name
    that never resolves without a word, and a system resolver can take long to give up)."""
    import concurrent.futures
    import socket

    host, _, port = url.split(":", 1)[1].rpartition(":")
    if not host or not port.isdigit():
        raise OSError(f"give HOST:PORT after {url.split(':', 1)[0]}:")
    pool = concurrent.futures.ThreadPoolExecutor(1)
    try:
        pool.submit(socket.getaddrinfo, host, int(port)).result(timeout=RESOLVE_TIMEOUT_S)
    except concurrent.futures.TimeoutError:
        raise OSError(f"host {host!r} did not resolve within {RESOLVE_TIMEOUT_S:g} s") from None
    except socket.gaierror as exc:
        raise OSError(f"host {host!r} does not resolve: {exc.strerror}") from None
    finally:
        pool.shutdown(wait=False)


def sign_frames(frames: list[TimedFrame], key: bytes) -> list[TimedFrame]:
    """The frames re-packed and signed with `key` (32 bytes), as each vehicle would sign them, keeping
    their sysid, compid and sequence numbers (`logs replay --signing-key`, for a signed ground station)."""
    from pymavlink.dialects.v20 import common as mavlink

    from mavfleet.logs.mavlink_frames import Frame

    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    signers: dict[tuple[int, int], mavlink.MAVLink] = {}
    start = signing_timestamp_now()
    out = []
    for f in frames:
        msgs = [m for m in parse_buffer(f.frame.data, parser) if m.get_type() != "BAD_DATA"]
        if not msgs:
            continue
        msg = msgs[0]
        key_ids = (msg.get_srcSystem(), msg.get_srcComponent())
        mav = signers.get(key_ids)
        if mav is None:
            mav = signers[key_ids] = mavlink.MAVLink(None, srcSystem=key_ids[0], srcComponent=key_ids[1])
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, start
        mav.seq = msg.get_seq()
        data = bytes(msg.pack(mav))
        out.append(TimedFrame(f.time_ns, f.sysid, f.link, f.direction, Frame(data, *key_ids, f.frame.msgid)))
    return out


def replay(
    frames: list[TimedFrame],
    targets: list,
    speed: float = 1.0,
    loop: bool = False,
    progress: Callable[[float, float, ReplayStats], None] | None = None,
    stop: threading.Event | None = None,
) -> ReplayStats:
    """Send every frame to every target on schedule; returns when done, or when `stop` is set.

    `progress(log_time_s, duration_s, stats)` is called about four times a second.
    """
    if speed < 0:
        raise ExportError(S("speed"), f" {speed:g}: must be >= 0 (0: as fast as possible)")
    stats = ReplayStats()
    if not frames:
        return stats
    t0 = frames[0].time_ns
    duration = (frames[-1].time_ns - t0) * 1e-9
    stop = stop or threading.Event()
    next_poll = next_progress = 0.0
    while not stop.is_set():
        start = time.monotonic()
        if stats.passes == 0:
            stats.start_wall_s = start
        for f in frames:
            offset = (f.time_ns - t0) * 1e-9
            due = start + offset / speed if speed > 0 else time.monotonic()
            while True:
                now = time.monotonic()
                if now >= next_poll:
                    _drain(targets)
                    next_poll = now + POLL_PERIOD_S
                if progress is not None and now >= next_progress:
                    progress(offset, duration, stats)
                    next_progress = now + 0.25
                if stop.is_set():
                    return stats
                wait = due - now
                if wait <= 0:
                    break
                time.sleep(wait - SPIN_S if wait > SPIN_S else 0)
            for t in targets:
                with contextlib.suppress(OSError):  # a target that went away (TCP client gone): the others go on
                    t.write(f.frame.data)
            stats.lateness_s.append(time.monotonic() - due)
            stats.frames += 1
            stats.stopped_at_s = f.time_ns * 1e-9
        stats.passes += 1
        if not loop:
            break
    if progress is not None:
        progress(duration, duration, stats)
    return stats


def _drain(targets: list) -> None:
    """Read and drop whatever arrived: a replay never answers."""
    for t in targets:
        try:
            for _ in range(100):
                if not t.recv():
                    break
        except OSError:
            pass
