"""A run's recording in a process of its own: its records become the MCAP file and the live view on another core.

    rec = RunRecorder(RecordingSettings(path="run.mcap", metadata=meta, frame_origin=origin))
    rec.write(("state", time_us, sysid, fields))    # any record (logs.recorder.RECORD_KINDS), as McapRecorder.write
    rec.event(time_us, sysid, severity, text)       # and the McapRecorder methods a formation daemon calls
    rec.close()                                     # the rest, the file's summary; raises if the recording failed

A lockstep run records about 800 messages per simulated second per vehicle, and encoding them, building the MCAP
chunks, compressing them and serving the live view cost the run about a fifth of its time when done in its process.
Here the run's process only gathers the records and hands them over in batches of `batch_records` (`pack_records`:
marshal's format, half pickle's cost a record each way), through a pipe to `python -m mavfleet.logs.recorder_process`,
which writes them with the same McapRecorder: the file and the live view are what an in-process recorder makes of
the same records, message for message. It is a plain subprocess, not a multiprocessing one, so a user's script
needs no `__main__` guard and a daemonic worker (Dask's) may record too; it loads only mavfleet.logs.

The process runs in a session of its own, so a Ctrl-C or a stop signal meant for the run reaches only the run's
process, which closes the recording; it finishes the file when the records stop coming, after close() and also when
the run's process dies, so a crash leaves a whole file. A live view whose port was taken since the check is said
(`log`) and the run is recorded without it, as a live fleet's recording process does.
"""

from __future__ import annotations

import contextlib
import marshal
import os
import pickle
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.logs.live_view import LiveView, LiveViewError, LiveViewSettings, LiveViewStats, live_view_line
from mavfleet.logs.recorder import McapRecorder, check_new_log
from mavfleet.logs.schemas import SCENE_TOPIC

BATCH_RECORDS = 256  # records per hand-over: a few dozen ticks of a lockstep run, ~50 kB packed
READY_TIMEOUT_S = 60.0  # wall seconds the process may take to start (its imports, on a loaded machine)
FINISH_TIMEOUT_S = 60.0  # wall seconds it may take to write what it was handed and the summary


@dataclass(frozen=True)
class RecordingSettings:
    """What a run records and where."""

    path: Path | None = None  # the MCAP file; None: the live view only
    metadata: dict[str, str] = field(default_factory=dict)  # the file's "mavfleet" metadata record
    frame_origin: GeodeticPoint | None = None  # the shared frame's origin (lat, lon deg, alt m AMSL)
    overwrite: bool = False  # replace a file that exists (the CLI's --force)
    live: LiveViewSettings | None = None  # serve the live view (--foxglove) there
    batch_records: int = BATCH_RECORDS  # records handed over together; 1: each at once (a live daemon's few)


class RunRecorder:
    """The recording of one run (see the module's docstring): the records go to a process of its own.

    The file is checked (logs.recorder.check_new_log) and created here, and the live view's port checked free, so a
    bad --record or --foxglove is refused before the run starts, naming it. `log` hears where the live view listens,
    once it does, and why it does not if its port was taken since."""

    def __init__(self, settings: RecordingSettings, log: Callable[[str], None] | None = None) -> None:
        self.settings = settings
        self.live_stats: LiveViewStats | None = None  # the live view's, once closed
        self._log = log
        self._pending: list[tuple] = []
        self._ready = False
        self._broken = False  # the process said an error or went away: it is told nothing more
        path = settings.path
        if path is not None:
            check_new_log(path, settings.overwrite)
        if settings.live is not None:
            settings.live.check_free()
        if path is not None:
            try:  # the file exists from now, so a folder that is not there is said before the run
                path.open("wb").close()
            except OSError as exc:
                raise OSError(f"cannot write the log {path}: {exc.strerror}") from None
        from_parent, to_child = os.pipe()
        from_child, to_parent = os.pipe()
        self._process = subprocess.Popen([sys.executable, "-m", __name__, str(from_parent), str(to_parent)],
                                         pass_fds=(from_parent, to_parent), start_new_session=True)  # fmt: skip
        os.close(from_parent)
        os.close(to_parent)
        self._out = Connection(to_child, readable=False)
        self._in = Connection(from_child, writable=False)
        self._out.send(settings)
        if settings.live is not None and settings.live.port == 0:  # the port it takes is only known there
            self._await_ready()

    # -- the records ----------------------------------------------------------------------------------------
    def write(self, record: tuple) -> None:
        """One record (logs.recorder.RECORD_KINDS), handed over with the rest of its batch."""
        pending = self._pending
        pending.append(record)
        if len(pending) >= self.settings.batch_records:
            self._hand_over()

    def event(self, time_us: int, sysid: int, severity: int, text: str) -> None:
        self.write(("event", time_us, sysid, severity, text))

    def formation(self, time_us: int, sysid: int, tick: dict) -> None:
        self.write(("formation", time_us, sysid, tick))

    def scene(self, time_us: int, update: dict, topic: str = SCENE_TOPIC) -> None:
        self.write(("scene", time_us, update, topic))

    def _hand_over(self) -> None:
        if self._broken:
            self._pending.clear()
            return
        if not self._ready:  # still starting: the records wait here, not in a pipe the run would block on
            if not self._in.poll():
                return
            self._on_ready(self._reply("ready"))
        try:
            self._out.send_bytes(pack_records(self._pending))
        except OSError:
            self._broken = True
            raise OSError(f"the recording process stopped ({self._exit()}): {self._where()} ends there") from None
        self._pending = []

    # -- starting and finishing ---------------------------------------------------------------------------
    def _await_ready(self) -> None:
        if not self._in.poll(READY_TIMEOUT_S):
            raise OSError(f"the recording process did not start within {READY_TIMEOUT_S:g} s")
        self._on_ready(self._reply("ready"))

    def _on_ready(self, ready: tuple[int | None, str | None]) -> None:
        self._ready = True
        port, warning = ready
        live = self.settings.live
        if self._log is not None:
            if port is not None:
                self._log(live_view_line(f"{live.host}:{port}"))
            if warning is not None:
                self._log(warning)

    def _reply(self, expected: str):
        """The process's next message, which must be `expected`; its error raised as an OSError."""
        try:
            kind, value = self._in.recv()
        except (EOFError, OSError):
            kind, value = "error", f"the recording process stopped ({self._exit()})"
        if kind == expected:
            return value
        self._broken = True
        raise OSError(value if kind == "error" else f"the recording process said {kind!r}, not {expected!r}")

    def close(self) -> None:
        """Hand over the rest and let the process finish the file (its summary) and stop the live view; raises
        OSError if the recording failed (a full disk), naming the file, unless that was said already (raised by
        write, which the run stopped on)."""
        if self._process is None:
            return
        try:
            if self._broken:
                return
            if not self._ready:
                self._await_ready()
            if self._pending:
                self._hand_over()
            self._out.send_bytes(b"")
            if not self._in.poll(FINISH_TIMEOUT_S):
                raise OSError(f"the recording process did not finish {self._where()} within {FINISH_TIMEOUT_S:g} s")
            error, stats = self._reply("done")
            self.live_stats = LiveViewStats(*stats) if stats is not None else None
            if error is not None:
                raise OSError(error)
        finally:
            self._out.close()
            self._in.close()
            try:
                self._process.wait(FINISH_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self._process.kill()
            self._process = None

    def _exit(self) -> str:
        try:
            code = self._process.wait(1.0)
        except subprocess.TimeoutExpired:
            return "still running"
        return f"exit code {code}"

    def _where(self) -> str:
        path = self.settings.path
        return f"the log {path}" if path is not None else "the live view"


def pack_records(records: list[tuple]) -> bytes:
    """A batch of records as the pipe carries it: in marshal's format when marshal can write every record (the
    records are tuples of numbers, strings, bytes and dicts of them), else pickled (a record holding a numpy
    scalar, a named tuple). Both processes run the same Python, whose marshal format it is. Marshal remembers
    only the objects referenced more than once, pickle every tuple it wrote: the 163,000 records of a lockstep
    paper run are dumped in 57 ms against pickle's 141 and loaded in 92 against 179 (warm, best of five)."""
    try:
        return marshal.dumps(records)
    except ValueError:  # "unmarshallable object"
        return pickle.dumps(records, protocol=pickle.HIGHEST_PROTOCOL)


def unpack_records(data: bytes) -> list[tuple]:
    """pack_records' batch back: a pickle starts with its PROTO opcode, which no marshalled list does."""
    return pickle.loads(data) if data[0] == PICKLE_PROTO else marshal.loads(data)


PICKLE_PROTO = pickle.PROTO[0]  # 0x80; a marshalled list starts with "[" (0x5b, or 0xdb flagged as referenced)


def serve(receive: Connection, reply: Connection) -> None:
    """The recording process: its settings, then each batch it is handed written, until the empty one or the end
    of the pipe (the run's process gone: what it handed over is written, and the file finished)."""
    settings: RecordingSettings = receive.recv()
    view, warning = None, None
    if settings.live is not None:
        try:
            view = LiveView(settings.live)
        except LiveViewError as exc:  # taken since the run checked it: the run goes on, its log whole
            warning = f"{exc}; the run flies on without the live view"
    recorder = None
    if settings.path is not None or view is not None:
        try:
            recorder = McapRecorder(settings.path, settings.metadata, settings.frame_origin, overwrite=True,
                                    live=view)  # fmt: skip
        except OSError as exc:
            if view is not None:
                view.close()
            reply.send(("error", f"cannot write the log {settings.path}: {exc.strerror or exc}"))
            return
    reply.send(("ready", (view.port if view is not None else None, warning)))
    error = None
    at_us = 0
    while True:
        try:
            data = receive.recv_bytes()
        except (EOFError, OSError):
            break
        if not data:
            break
        if recorder is None:
            continue  # nothing to write to: drain only
        records = unpack_records(data)
        try:
            for record in records:
                recorder.write(record)
            at_us = records[-1][1]
        except OSError as exc:
            error = (f"recording stopped at log time {at_us / 1e6:.1f} s: cannot write {settings.path}: "
                     f"{exc.strerror or exc}")  # fmt: skip
            recorder.abandon()  # the live view, if any, goes on
            recorder = recorder if recorder.live is not None else None
    if recorder is not None:
        try:
            recorder.close()
        except OSError as exc:
            error = error or f"cannot finish {settings.path}: {exc.strerror or exc}"
    stats = recorder.live_stats if recorder is not None else None
    with contextlib.suppress(OSError):
        reply.send(("done", (error, None if stats is None else (stats.published, stats.unwatched))))


if __name__ == "__main__":
    serve(Connection(int(sys.argv[1]), writable=False), Connection(int(sys.argv[2]), readable=False))
