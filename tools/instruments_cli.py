"""`mavfleet instruments`: the avionics page (tools.instruments.server) from the command line."""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

from mavfleet.tools.cli_types import positive_seconds
from mavfleet.tools.instruments.server import DEFAULT_CONNECT, Fleet, feed_from_connection, feed_from_log, serve


def add_arguments(ap: argparse.ArgumentParser) -> None:
    source = ap.add_mutually_exclusive_group()
    source.add_argument("--connect", default=None, metavar="URL",
                        help=f"MAVLink to read (mavutil or MAVSDK-style URL; default {DEFAULT_CONNECT}, a live "
                        "fleet's GCS link)")  # fmt: skip
    source.add_argument("--replay", default=None, metavar="FILE.mcap", help="a recorded flight, on its schedule")
    ap.add_argument("--speed", type=float, default=1.0, help="with --replay: times the recorded pace")
    ap.add_argument("--port", type=int, default=8080, help="the page's HTTP port on 127.0.0.1")
    ap.add_argument(
        "--duration", type=positive_seconds, default=None, metavar="S", help="stop after this many wall seconds"
    )


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: must be in 1..65535")
    if args.replay is not None and not Path(args.replay).is_file():
        raise ValueError(f"--replay {args.replay}: no such file")
    if not args.speed > 0:
        raise ValueError(f"--speed {args.speed:g}: must be > 0")
    fleet, stop = Fleet(), threading.Event()
    try:
        server = serve(fleet, args.port, stop)
    except OSError as exc:
        raise OSError(f"--port {args.port}: cannot serve on 127.0.0.1: {exc.strerror or exc}") from None
    source = f"replay of {args.replay}" if args.replay else (args.connect or DEFAULT_CONNECT)
    if args.replay:
        feed = threading.Thread(target=feed_from_log, args=(fleet, args.replay, args.speed, stop), daemon=True)
    else:
        feed = threading.Thread(target=feed_from_connection, args=(fleet, args.connect or DEFAULT_CONNECT, stop),
                                daemon=True)  # fmt: skip
    feed.start()
    print(f"mavfleet instruments: http://127.0.0.1:{args.port}/ fed by {source}; Ctrl-C stops", flush=True)
    started = time.monotonic()
    try:
        while args.duration is None or time.monotonic() - started < args.duration:
            time.sleep(0.2)
            if not feed.is_alive() and not args.replay:
                raise RuntimeError(f"{source}: the MAVLink connection ended")
    finally:
        stop.set()
        server.shutdown()
        server.server_close()
    print(f"mavfleet instruments: {fleet.messages} messages from {len(fleet.vehicles)} vehicles", flush=True)
    return 0
