"""A run's recording in a process of its own (logs.recorder_process): the same file an in-process recorder writes,
a whole file when the run's process dies, no `__main__` guard needed, a daemonic worker may record, and a bad
--record or a view whose port was taken since its check is said, not lost."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections import namedtuple
from pathlib import Path

import pytest

from mavfleet.logs.live_view import LiveViewSettings
from mavfleet.logs.reader import LogReader
from mavfleet.logs.recorder import McapRecorder
from mavfleet.logs.recorder_process import (
    PICKLE_PROTO,
    RecordingSettings,
    RunRecorder,
    pack_records,
    serve,
    unpack_records,
)
from mavfleet.tools.formation_run import run_lockstep
from mavfleet.tools.scenario import load_scenario

SCENARIOS = Path(__file__).parents[1] / "scenarios"
WALL_CLOCK_FIELDS = ("solve_ms",)  # what an agent tick measures on the wall clock: the one thing two runs differ in


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message of a log, (topic, log time ns, data), in the file's order; wall-clock fields of agent ticks
    blanked."""
    import json

    out = []
    for m in LogReader(path).messages():
        data = bytes(m.data)
        if m.topic.startswith("/formation/vehicle"):
            tick = json.loads(data)
            data = json.dumps({k: v for k, v in tick.items() if k not in WALL_CLOCK_FIELDS}).encode()
        out.append((m.topic, m.log_time_ns, data))
    return out


def whole(path: Path) -> bool:
    """The file read to its end: summary and indexes present, nothing lost."""
    reader = LogReader(path)
    for _ in reader.messages():
        pass
    return reader.report.complete and not reader.report.losses


def test_a_run_recorded_in_its_own_process_holds_what_an_in_process_recorder_writes(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIOS / "tiny.toml")
    here, there = tmp_path / "here.mcap", tmp_path / "there.mcap"
    recorder = McapRecorder(here, frame_origin=scenario.formation.origin)
    try:
        run_lockstep(scenario, recorder)
    finally:
        recorder.close()
    process = RunRecorder(RecordingSettings(there, frame_origin=scenario.formation.origin))
    try:
        run_lockstep(scenario, process)
    finally:
        process.close()
    ours, theirs = messages(here), messages(there)
    assert len(ours) > 10_000 and sorted(theirs) == sorted(ours)
    assert whole(there)


def test_the_run_process_killed_mid_flight_leaves_a_whole_log(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    run = subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "run", str(SCENARIOS / "short.toml"),
                            "--record", str(log), "--quiet"], stdout=subprocess.DEVNULL)  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        while (not log.exists() or log.stat().st_size < 500_000) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert run.poll() is None, "the run ended before it could be killed"
    finally:
        run.kill()  # SIGKILL: no handler, no finally of the run's process runs
        run.wait()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        info = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "logs", "info", str(log)],
                              capture_output=True, text=True)  # fmt: skip
        if "state:     complete" in info.stdout:
            break
        time.sleep(0.5)
    assert "state:     complete (summary and indexes present)" in info.stdout, info.stdout + info.stderr
    assert sum(1 for m in LogReader(log).messages() if m.topic == "/vehicle1/state") > 1000


SCRIPT = """
from pathlib import Path
from mavfleet.logs.recorder_process import RecordingSettings, RunRecorder

rec = RunRecorder(RecordingSettings(Path({path!r})))
for k in range(1000):
    rec.write(("raw", 1000 * k, "/vehicle1/test", "json", b"{{}}"))
rec.event(1_000_000, 1, 6, "done")
rec.close()
print("recorded")
"""


def test_a_users_script_without_a_main_guard_and_a_daemonic_worker_both_record(tmp_path: Path) -> None:
    script = tmp_path / "record.py"
    script.write_text(SCRIPT.format(path=str(tmp_path / "script.mcap")))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "recorded", done.stderr
    assert sum(1 for _ in LogReader(tmp_path / "script.mcap").messages()) == 1001
    daemonic = textwrap.dedent("""
        import multiprocessing as mp, runpy, sys
        if __name__ == "__main__":
            p = mp.get_context("spawn").Process(target=runpy.run_path, args=(sys.argv[1],), daemon=True)
            p.start(); p.join(120); sys.exit(p.exitcode)
    """)
    (tmp_path / "daemonic.py").write_text(daemonic)
    script.write_text(SCRIPT.format(path=str(tmp_path / "daemonic.mcap")))
    done = subprocess.run([sys.executable, str(tmp_path / "daemonic.py"), str(script)], capture_output=True,
                          text=True, timeout=180)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sum(1 for _ in LogReader(tmp_path / "daemonic.mcap").messages()) == 1001


def test_a_log_in_a_missing_folder_is_refused_before_the_run(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "run.mcap"
    with pytest.raises(OSError) as refused:
        RunRecorder(RecordingSettings(missing))
    assert str(refused.value) == f"cannot write the log {missing}: No such file or directory"
    with pytest.raises(ValueError, match="the file exists"):
        (tmp_path / "old.mcap").write_bytes(b"another run's")
        RunRecorder(RecordingSettings(tmp_path / "old.mcap"))
    assert (tmp_path / "old.mcap").read_bytes() == b"another run's"


def test_a_view_whose_port_was_taken_since_the_check_is_said_and_the_log_is_whole(tmp_path: Path) -> None:
    """serve(), the recording process's own code, run here on two pipes: its live view cannot listen, so it says
    why when it is ready and writes the file whole."""
    from multiprocessing.connection import Connection

    log = tmp_path / "run.mcap"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        to_serve, from_us = Connection(down_w, readable=False), Connection(down_r, writable=False)
        to_us, from_serve = Connection(up_w, readable=False), Connection(up_r, writable=False)
        to_serve.send(RecordingSettings(log, live=LiveViewSettings(port=port)))
        to_serve.send_bytes(__import__("pickle").dumps([("raw", 1000 * k, "/v/t", "json", b"{}") for k in range(10)]))
        to_serve.send_bytes(b"")
        serve(from_us, to_us)
    kind, (got_port, warning) = from_serve.recv()
    assert kind == "ready" and got_port is None
    assert f"127.0.0.1:{port}: cannot listen there" in warning and "flies on without the live view" in warning
    assert from_serve.recv() == ("done", (None, None))
    assert sum(1 for _ in LogReader(log).messages()) == 10


Point = namedtuple("Point", "x y")  # at module level, where pickle finds it


def test_a_batch_crosses_the_pipe_as_it_was_made_marshalled_or_pickled() -> None:
    """Plain records go in marshal's format; a record holding what marshal cannot write (a numpy scalar, a named
    tuple) makes its batch a pickle: each comes back equal, of the same types."""
    import numpy as np

    state = ("state", 4000, 1, (4000, (1.0, -2.0, 3.5), True, "OFFBOARD", None, 2**40))
    plain = [state, ("frame", 4000, 1, "api", "out", b"\xfd\x09\x00"), ("formation", 4000, 1, {"slot": (1.0, 2.0)})]
    packed = pack_records(plain)
    assert packed[0] != PICKLE_PROTO and unpack_records(packed) == plain
    point = Point(1.0, 2.0)
    odd = [*plain, ("scene", 4000, {"x": np.float64(0.25), "p": point})]
    packed = pack_records(odd)
    assert packed[0] == PICKLE_PROTO
    back = unpack_records(packed)
    assert back == odd and type(back[-1][2]["x"]) is np.float64 and type(back[-1][2]["p"]) is type(point)


def test_ctrl_c_to_the_run_ends_it_with_a_whole_log(tmp_path: Path) -> None:
    """Ctrl-C reaches the terminal's process group, the run's process; the recording process, in a session of its
    own, is stopped by the run and finishes the file."""
    log = tmp_path / "run.mcap"
    run = subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "run", str(SCENARIOS / "short.toml"),
                            "--record", str(log), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 120
    while (not log.exists() or log.stat().st_size < 500_000) and time.monotonic() < deadline:
        time.sleep(0.1)
    os.killpg(run.pid, signal.SIGINT)
    _, err = run.communicate(timeout=60)
    assert run.returncode == 130, err
    assert whole(log)


def test_a_log_that_cannot_grow_mid_run_is_said_after_the_flights_results_with_exit_1(tmp_path: Path) -> None:
    """The file system refuses more of the file part way (RLIMIT_FSIZE: EFBIG, as a full disk's ENOSPC): the
    flight goes on, its Table 2 is printed, the recording's failure is one line naming the file, exit 1; what was
    written reads."""
    log = tmp_path / "run.mcap"
    limited = textwrap.dedent(f"""
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
        from mavfleet.tools.cli import main
        sys.exit(main(["run", {str(SCENARIOS / "tiny.toml")!r}, "--quiet", "--record", {str(log)!r}]))
    """)
    done = subprocess.run([sys.executable, "-c", limited], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, done.stderr
    assert "max|err x|" in done.stdout and "message stream sha256" in done.stdout
    said = done.stderr.strip().splitlines()
    assert len(said) == 1 and said[0].startswith("mavfleet run: recording stopped at log time "), said
    assert f"cannot write {log}: File too large" in said[0]
    assert sum(1 for _ in LogReader(log).messages()) > 1000
