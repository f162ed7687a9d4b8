"""What the live view (`--foxglove`) costs the flight, with a viewer subscribed to every channel.

    python -m mavfleet.tools.bench.live_view [--runs 9] [--count 32] [--seconds 20]

- lockstep: `mavfleet run paper --quiet` in a process of its own, without and with `--foxglove` and a viewer
  (tools.bench.foxglove_viewer: a real WebSocket client on Foxglove's protocol, in this process) subscribed to
  every channel, alternating, --runs each; the wall time of each, median, and the median of the runs' ratios,
  each run with the view against the run without it just before it (a shared host's speed drifts by more than the
  target within minutes: a pair of runs side by side in time sees less of it). Target: at most 1.10. Beside them
  the same run with `--record` (no view): the view's messages are the recording's, built alike.
- live: `mavfleet sitl --count 32 --duration 20 --foxglove` at 1x with a viewer subscribed to every vehicle's
  state; the speed the viewer saw the fleet fly at (the slope of the states' log times against their arrival on
  the viewer's monotonic clock, all vehicles together) and the fleet's own wall time for its 20 simulated
  seconds, from "vehicles running" to its end. Target: the viewer sees at least 0.98x, and the fleet says
  nothing of running behind its schedule.

Exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mavfleet.tools.bench.foxglove_viewer import Viewer, free_port

TARGET_LOCKSTEP_RATIO = 1.10
TARGET_LIVE_SPEED = 0.98
FIRST_INSTANCE = 180  # the live fleet's instances: clear of a developer's fleet and of the test suite's
GCS_PORT = 19650  # the live fleet's GCS link: nobody's ground station


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "mavfleet.tools.cli", *args]


def paper_wall_s(live: bool, record: Path | None = None) -> float:
    """Wall seconds of one lockstep paper run, with a live view and its viewer or without, recorded or not."""
    port = free_port()
    args = ["run", "paper", "--quiet", *(["--foxglove", f"127.0.0.1:{port}"] if live else []),
            *(["--record", str(record), "--force"] if record else [])]  # fmt: skip
    t = time.perf_counter()
    proc = subprocess.Popen(cli(*args), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    viewer = Viewer(port) if live else None
    out, _ = proc.communicate()
    wall = time.perf_counter() - t
    if viewer is not None:
        viewer.close()
        if not viewer.received:
            raise SystemExit("the viewer received nothing from the live view")
    if proc.returncode != 0:
        raise SystemExit(f"the paper run failed:\n{out}")
    return wall


def bench_lockstep(runs: int) -> tuple[float, float, float, float, float]:
    """(median s without, median s with the live view, median s with --record instead, the median of the runs' ratios
    with the view to without, the same for --record), alternating."""
    bare, live, recorded = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(runs):
            bare.append(paper_wall_s(False))
            live.append(paper_wall_s(True))
            recorded.append(paper_wall_s(False, Path(tmp) / "paper.mcap"))
            print(f"  paper run: {bare[-1]:.1f} s without, {live[-1]:.1f} s with --foxglove and a viewer, "
                  f"{recorded[-1]:.1f} s with --record", flush=True)  # fmt: skip
    ratios = [v / b for v, b in zip(live, bare, strict=True)]
    recorded_ratios = [r / b for r, b in zip(recorded, bare, strict=True)]
    return (statistics.median(bare), statistics.median(live), statistics.median(recorded), statistics.median(ratios),
            statistics.median(recorded_ratios))  # fmt: skip


def bench_live(count: int, seconds: float) -> tuple[float, float, str]:
    """(the speed the viewer saw, the fleet's wall s for `seconds` simulated, what the fleet printed)."""
    port = free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "fleet.log"
        with log.open("w") as out:
            proc = subprocess.Popen(cli("sitl", "--count", str(count), "--first-instance", str(FIRST_INSTANCE),
                                        "--gcs-port", str(GCS_PORT), "--duration", f"{seconds:g}",
                                        "--foxglove", f"127.0.0.1:{port}"),
                                    stdout=out, stderr=subprocess.STDOUT,
                                    env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
            viewer = Viewer(port, topics=r"/vehicle\d+/state", timeout_s=120)
            started = None
            while proc.poll() is None:
                if started is None and " vehicles running" in log.read_text():
                    started = time.monotonic()
                time.sleep(0.05)
            ended = time.monotonic()
            viewer.close()
        printed = log.read_text()
    if proc.returncode != 0 or started is None:
        raise SystemExit(f"the fleet failed:\n{printed}")
    got = viewer.received
    if len(got) < 100:
        raise SystemExit(f"the viewer received {len(got)} states")
    arrival = np.array([r.at_s for r in got])
    log_s = np.array([r.log_time_ns * 1e-9 for r in got])
    keep = log_s > log_s.min() + 2.0  # past the boot, with every vehicle subscribed
    slope = float(np.polyfit(arrival[keep], log_s[keep], 1)[0])
    return slope, ended - started, printed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--count", type=int, default=32, help="the live fleet's vehicles")
    ap.add_argument("--seconds", type=float, default=20.0, help="the live fleet's simulated seconds")
    ap.add_argument("--skip-lockstep", action="store_true")
    args = ap.parse_args(argv)
    missed = []
    if not args.skip_lockstep:
        bare, live, recorded, ratio, recorded_ratio = bench_lockstep(args.runs)
        ok = ratio <= TARGET_LOCKSTEP_RATIO
        missed += [] if ok else ["lockstep"]
        print(f"lockstep paper run, median of {args.runs}: {bare:.2f} s without (baseline), {live:.2f} s with "
              f"--foxglove and a viewer of every channel: median ratio of the pairs {ratio:.3f}, target <= "
              f"{TARGET_LOCKSTEP_RATIO:.2f} {'met' if ok else 'MISSED'}; with --record instead {recorded:.2f} s "
              f"(median ratio {recorded_ratio:.3f}: building the messages the view and the file share)")  # fmt: skip
    speed, wall, printed = bench_live(args.count, args.seconds)
    behind = "behind" in printed
    ok = speed >= TARGET_LIVE_SPEED and not behind
    missed += [] if ok else ["live"]
    print(f"live fleet of {args.count} at 1x with a viewer of every state: the viewer saw {speed:.3f}x (target >= "
          f"{TARGET_LIVE_SPEED:.2f}), {args.seconds:g} s simulated in {wall:.1f} s wall (baseline: "
          f"{args.seconds:g} s), {'the fleet fell behind' if behind else 'never behind its schedule'}: "
          f"{'met' if ok else 'MISSED'}")  # fmt: skip
    for line in printed.splitlines():
        if "live view:" in line or "behind" in line:
            print(f"  fleet: {line}")
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
