"""A live fleet's recording process: it appends every worker's chunks to one MCAP file, and serves the live view."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import sys
import time

from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.live_view import LiveView, LiveViewError, LiveViewSettings
from mavfleet.logs.recorder import McapRecorder, channel_block
from mavfleet.sitl.fleet_reports import RecordingFailed

RECORDER_WRITE_FAILED = 1  # the recording process's exit status when it could not write the log
POLL_S = 0.02  # the wait between passes over the workers' queues when none had anything


def run_recorder(
    path: str | None,
    records: list[mp.Queue],
    gone,
    metadata: dict[str, str],
    origin: GeodeticPoint | None = None,
    overwrite: bool = False,
    reports: mp.Queue | None = None,
    live: LiveViewSettings | None = None,
) -> None:
    """Append every worker's chunks (logs.recorder.WorkerChunk, one queue a worker) to one MCAP file until each
    worker said it is done, or died (`gone[w]` set by the fleet's parent: its queue is read no more, since a
    worker killed mid-write leaves a part of a message there), so the survivors are recorded to the end.
    With `live`, the chunks' messages are served to Foxglove viewers too (logs.live_view); `path` None: only there.

    `origin` is the shared frame's: the fleet's home, where the vehicles' layout is measured from.
    A write error (a full disk) stops the recording with a RecordingFailed on `reports` and exit status 1,
    but the queues are still drained to the end, so the workers never block on them and the fleet flies on.
    The stop signals are the parent's (it stops the workers, which end their parts): they are ignored here.
    """
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, signal.SIG_IGN)
    parent = os.getppid()
    failed = False
    last_us = 0

    def warn(text: str) -> None:
        if reports is not None:
            reports.put(RecordingFailed(text))

    def stop_recording(text: str) -> None:
        nonlocal failed
        failed = True
        warn(text)

    def cannot_write(exc: OSError) -> str:
        return (f"recording stopped at log time {last_us / 1e6:.1f} s: cannot write {path}: "
                f"{exc.strerror or exc}; the fleet flies on unrecorded")  # fmt: skip

    recorder: McapRecorder | None = None
    view = None
    try:
        view = LiveView(live) if live is not None else None
    except LiveViewError as exc:  # taken since the fleet checked it: the fleet flies on, its log whole
        warn(f"{exc}; the fleet flies on without the live view")
    try:
        if path is not None or view is not None:
            recorder = McapRecorder(path, metadata, origin, overwrite=overwrite,
                                    channel_ids=channel_block(0, len(records)), live=view)  # fmt: skip
    except OSError as exc:
        stop_recording(cannot_write(exc))
        recorder = McapRecorder(None, channel_ids=channel_block(0, len(records)), live=view) if view else None
    open_parts = set(range(len(records)))
    while open_parts:
        got = False
        for w in sorted(open_parts):
            if gone[w]:
                open_parts.discard(w)
                continue
            try:
                item = records[w].get_nowait()
            except queue.Empty:
                continue
            got = True
            if item is None:
                open_parts.discard(w)
            elif recorder is not None:  # else the recording stopped: drain only
                try:
                    recorder.add_chunk(item)
                    last_us = max(last_us, item.end_us)
                except OSError as exc:
                    stop_recording(cannot_write(exc))
                    recorder.abandon()  # the live view, if any, goes on
                    recorder = recorder if recorder.live is not None else None
        if not got:
            if os.getppid() != parent:
                break
            time.sleep(POLL_S)
    if recorder is not None:
        try:
            recorder.close()
        except OSError as exc:
            stop_recording(f"cannot finish {path}: {exc.strerror or exc}")
        if recorder.live_stats is not None:
            print(f"mavfleet sitl: {recorder.live_stats.line()}", flush=True)
    if failed:
        sys.exit(RECORDER_WRITE_FAILED)
