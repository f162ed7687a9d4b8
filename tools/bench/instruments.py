"""Benchmark: the instrument page's update rate in a real browser, while a live fleet flies.

    python -m mavfleet.tools.bench.instruments [--vehicles 8] [--seconds 20]

A live fleet of --vehicles (armed, hovering at 5 m, its GCS link to the instruments server's UDP
port), the server (`mavfleet instruments`, in this process) and headless Chromium (Debian's
chromium and chromium-driver, driven by Selenium from the `test` extra) showing the page. The page
stamps each vehicle's updates with performance.now(); over the last --seconds this prints each
vehicle's rate (updates per second) and its 95th-percentile interval, beside the server's own
period. Target (the world-and-instruments issue's): every vehicle's panel at >= 20 Hz; exit 1 if missed.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import tempfile
import threading
import time

import numpy as np

from mavfleet.sitl.fleet import FleetOutput, run_fleet
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.tools.instruments.browser import headless_chromium
from mavfleet.tools.instruments.server import PERIOD_S, Fleet, feed_from_connection, serve

TARGET_HZ = 20.0
FIRST_INSTANCE = 170  # ports clear of a fleet a developer may run
MAVLINK_PORT, HTTP_PORT = 14698, 18098
WARM_UP_S = 20.0  # the estimators converge and the vehicles climb


def fly(n: int, seconds: float) -> None:
    cfg = FleetConfig(count=n, first_instance=FIRST_INSTANCE, gcs_remote_port=MAVLINK_PORT, takeoff_m=5.0,
                      state_dir=tempfile.mkdtemp(prefix="mavfleet-bench-"))  # fmt: skip
    with open("/dev/null", "w") as quiet:
        run_fleet(cfg, seconds, FleetOutput.to_streams("fleet", quiet, quiet))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=20.0, help="wall seconds measured, after the warm-up")
    args = ap.parse_args(argv)
    fleet, stop = Fleet(), threading.Event()
    server = serve(fleet, HTTP_PORT, stop)
    threading.Thread(target=feed_from_connection, args=(fleet, f"udpin://127.0.0.1:{MAVLINK_PORT}", stop),
                     daemon=True).start()  # fmt: skip
    flight = mp.get_context("spawn").Process(target=fly, args=(args.vehicles, WARM_UP_S + args.seconds + 10))
    flight.start()
    browser = headless_chromium(1800, 2000)
    try:
        browser.get(f"http://127.0.0.1:{HTTP_PORT}/")
        time.sleep(WARM_UP_S)
        t0 = browser.execute_script("return performance.now()")
        time.sleep(args.seconds)
        frames = browser.execute_script("return window.mavfleetFrames")
        errors = browser.execute_script("return window.mavfleetErrors")
    finally:
        browser.quit()
        stop.set()
        server.shutdown()
        flight.terminate()
        flight.join(timeout=20)
    rates = {}
    print(f"instruments benchmark: {args.vehicles} vehicles of a live fleet, {args.seconds:g} s in headless "
          f"Chromium; the server pushes every {PERIOD_S * 1e3:.0f} ms what changed")  # fmt: skip
    for sysid, stamps in sorted(frames.items(), key=lambda kv: int(kv[0])):
        t = np.array([s for s in stamps if s >= t0])
        rates[sysid] = (len(t) - 1) / ((t[-1] - t[0]) / 1e3) if len(t) > 1 else 0.0
        p95 = float(np.percentile(np.diff(t), 95)) if len(t) > 2 else float("nan")
        print(f"  vehicle {sysid:>3}: {rates[sysid]:5.1f} Hz, 95th-percentile interval {p95:5.1f} ms")
    worst = min(rates.values()) if len(rates) == args.vehicles else 0.0
    met = worst >= TARGET_HZ and not errors
    print(f"median {statistics.median(rates.values()) if rates else 0:.1f} Hz, worst {worst:.1f} Hz over "
          f"{len(rates)} panels; page errors: {errors or 'none'}")  # fmt: skip
    print(f"target every panel >= {TARGET_HZ:g} Hz: {'met' if met else 'MISSED'}")
    return 0 if met else 1


if __name__ == "__main__":
    raise SystemExit(main())
