"""A live fleet's recording process: it appends every worker's chunks to one MCAP file."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import sys

from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.recorder import McapRecorder, channel_block
from mavfleet.sitl.fleet_reports import RecordingFailed

RECORDER_WRITE_FAILED = 1  # the recording process's exit status when it could not write the log


def run_recorder(
    path: str,
    records: mp.Queue,
    writers: int,
    metadata: dict[str, str],
    origin: GeodeticPoint | None = None,
    overwrite: bool = False,
    reports: mp.Queue | None = None,
) -> None:
    """Append every worker's chunks (logs.recorder.WorkerChunk) to one MCAP file until each worker said it is done.

    `origin` is the shared frame's: the fleet's home, where the vehicles' layout is measured from.
    A write error (a full disk) stops the recording with a RecordingFailed on `reports` and exit status 1,
    but the queue is still drained to the end, so the workers never block on it and the fleet flies on.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()
    failed = False
    done = 0
    last_us = 0

    def stop_recording(text: str) -> None:
        nonlocal failed
        failed = True
        if reports is not None:
            reports.put(RecordingFailed(text))

    def cannot_write(exc: OSError) -> str:
        return (f"recording stopped at log time {last_us / 1e6:.1f} s: cannot write {path}: "
                f"{exc.strerror or exc}; the fleet flies on unrecorded")  # fmt: skip

    recorder: McapRecorder | None = None
    try:
        recorder = McapRecorder(path, metadata, origin, overwrite=overwrite, channel_ids=channel_block(0, writers))
    except OSError as exc:
        stop_recording(cannot_write(exc))
    while done < writers:
        try:
            item = records.get(timeout=0.5)
        except queue.Empty:
            if os.getppid() != parent:
                break
            continue
        if item is None:
            done += 1
            continue
        if recorder is None:
            continue  # recording stopped: drain only
        try:
            recorder.add_chunk(item)
            last_us = max(last_us, item.end_us)
        except OSError as exc:
            stop_recording(cannot_write(exc))
            recorder.abandon()
            recorder = None
    if recorder is not None:
        try:
            recorder.close()
        except OSError as exc:
            stop_recording(f"cannot finish {path}: {exc.strerror or exc}")
    if failed:
        sys.exit(RECORDER_WRITE_FAILED)
