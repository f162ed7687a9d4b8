"""The study half's speed: `logs analyze`, `logs replay --speed 10` and `logs plot` of the paper run.

    python -m mavfleet.tools.bench.logs [--runs 5] [--log run.mcap]

It records the paper mission in lockstep (or takes --log), then:

- analyze: Table 2 from the recording (the scenario from its metadata, mission start from the
  daemon's ticks, truth from the 50 Hz channels), median over runs, against a bare `mcap` read
  of every message of the same file (mcap.reader.make_reader(...).iter_messages()) and its
  ratio. Target < 1 s.
- replay: every frame of the 180 s two-vehicle log at --speed 10 to a UDP receiver in another
  process, which stamps each datagram's arrival on the monotonic clock; the timing error is the
  arrival less the recorded schedule divided by 10. Target p99 < 5 ms.
- plot: every figure of `logs plot`. Target < 10 s.
- ulog: `logs export --ulog` of both vehicles, median over runs (target < 3 s), and pyulog reading each file
  (ULog(path), the slowest file's median; target < 2 s), beside the same bare mcap read.

Exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_ANALYZE_S = 1.0
TARGET_REPLAY_P99_MS = 5.0
TARGET_PLOT_S = 10.0
TARGET_ULOG_EXPORT_S = 3.0
TARGET_ULOG_READ_S = 2.0
REPLAY_SPEED = 10.0


def record_paper(path: Path) -> None:
    from mavfleet.tools.cli import main

    if main(["run", "paper", "--record", str(path), "--quiet"]) != 0:
        raise SystemExit("the paper run failed")


def bench_analyze(path: Path, runs: int) -> tuple[float, float]:
    """(median s of our analyze, median s of a bare mcap read of every message)."""
    from mcap.reader import make_reader

    from mavfleet.logs.reader import LogReader
    from mavfleet.tools.formation_run import errors_from_logs
    from mavfleet.tools.scenario import scenario_from_metadata

    ours, bare = [], []
    for _ in range(runs):
        t = time.perf_counter()
        scenario = scenario_from_metadata(LogReader(path).read_metadata()["mavfleet"], str(path))
        errors_from_logs(scenario, path, path)
        ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        with path.open("rb") as f:
            for _ in make_reader(f).iter_messages():
                pass
        bare.append(time.perf_counter() - t)
    return statistics.median(ours), statistics.median(bare)


def _receive(port_queue, out_queue, expected: int) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5.0)
    port_queue.put(sock.getsockname()[1])
    stamps = []
    try:
        while len(stamps) < expected:
            sock.recv(65536)
            stamps.append(time.monotonic())
    except TimeoutError:
        pass
    out_queue.put(stamps)


def bench_replay(path: Path) -> tuple[np.ndarray, float, int, int]:
    """(arrival errors s, sender's own lateness p99 ms, frames sent, frames received)."""
    from mavfleet.logs.export import recorded_frames
    from mavfleet.logs.replay import open_targets, replay

    frames, _ = recorded_frames(path)
    ctx = mp.get_context("spawn")
    ports, stamps_q = ctx.Queue(), ctx.Queue()
    rx = ctx.Process(target=_receive, args=(ports, stamps_q, len(frames)))
    rx.start()
    port = ports.get(timeout=30)
    targets = open_targets([f"udpout:127.0.0.1:{port}"])
    stats = replay(frames, targets, speed=REPLAY_SPEED)
    for t in targets:
        t.close()
    stamps = np.asarray(stamps_q.get(timeout=60))
    rx.join()
    t0 = frames[0].time_ns
    schedule = stats.start_wall_s + (np.asarray([f.time_ns for f in frames]) - t0) * 1e-9 / REPLAY_SPEED
    n = min(len(stamps), len(schedule))
    return stamps[:n] - schedule[:n], stats.lateness_p99_ms(), len(frames), len(stamps)


def bench_plot(path: Path, out: Path) -> float:
    from mavfleet.tools.log_plot import plot_log

    t = time.perf_counter()
    plot_log(path, out)
    return time.perf_counter() - t


def bench_ulog(path: Path, out: Path, runs: int) -> tuple[float, float]:
    """(median s of the export of every vehicle, the slowest file's median s of pyulog reading it)."""
    from pyulog import ULog

    from mavfleet.tools.ulog_export import write_ulogs

    exports, reads = [], {}
    for _ in range(runs):
        t = time.perf_counter()
        files = write_ulogs(path, out)
        exports.append(time.perf_counter() - t)
        for f, _ in files:
            t = time.perf_counter()
            ULog(str(f))
            reads.setdefault(f, []).append(time.perf_counter() - t)
    return statistics.median(exports), max(statistics.median(r) for r in reads.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mavfleet.tools.bench.logs", description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--log", type=Path, default=None, help="a recording of the paper run (default: record one)")
    args = ap.parse_args(argv)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        path = args.log or Path(tmp) / "paper.mcap"
        if args.log is None:
            print("recording the paper run in lockstep ...", flush=True)
            record_paper(path)
        print(f"log: {path} ({path.stat().st_size / 1e6:.1f} MB)")

        ours, bare = bench_analyze(path, args.runs)
        met = ours < TARGET_ANALYZE_S
        ok &= met
        print(f"analyze: median {ours:.3f} s  | bare mcap read of every message {bare:.3f} s  | ratio "
              f"{ours / bare:.2f}  | target < {TARGET_ANALYZE_S:g} s: {'met' if met else 'MISSED'}")  # fmt: skip

        err, sender_p99, sent, got = bench_replay(path)
        p50, p99 = np.percentile(np.abs(err), 50) * 1e3, np.percentile(np.abs(err), 99) * 1e3
        met = p99 < TARGET_REPLAY_P99_MS and got == sent
        ok &= met
        print(f"replay --speed {REPLAY_SPEED:g}: {sent} frames sent, {got} received; arrival error against the "
              f"schedule median {p50:.2f} ms p99 {p99:.2f} ms (sender's own lateness p99 {sender_p99:.2f} ms)  | "
              f"target p99 < {TARGET_REPLAY_P99_MS:g} ms: {'met' if met else 'MISSED'}")  # fmt: skip

        plot_s = bench_plot(path, Path(tmp) / "plots")
        met = plot_s < TARGET_PLOT_S
        ok &= met
        print(f"plot: {plot_s:.2f} s for every figure  | target < {TARGET_PLOT_S:g} s: {'met' if met else 'MISSED'}")

        export_s, read_s = bench_ulog(path, Path(tmp) / "ulog", args.runs)
        met = export_s < TARGET_ULOG_EXPORT_S and read_s < TARGET_ULOG_READ_S
        ok &= met
        print(f"ulog: export of both vehicles median {export_s:.2f} s (target < {TARGET_ULOG_EXPORT_S:g} s), pyulog "
              f"reads the slowest file in {read_s:.2f} s (target < {TARGET_ULOG_READ_S:g} s), beside the bare mcap "
              f"read {bare:.3f} s: {'met' if met else 'MISSED'}")  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
