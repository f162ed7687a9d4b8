"""A live fleet survives its own faults, and never loses data by its own hand.

Real `mavfleet sitl` processes on loopback: one vehicle's physics made to diverge while its worker
flies another; a log that exists; a port in use with --record; a full disk (/dev/full, which
fails every write with ENOSPC, as a full file system does); the recording process killed (as the
OOM killer would); bad ports; Ctrl-C.
"""

from __future__ import annotations

import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from tests.interop.conftest import TEST_GCS_PORT, mavutil_connection, sitl_command

CLI = [sys.executable, "-m", "mavfleet.tools.cli"]


def sitl(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*sitl_command(), *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_a_vehicle_whose_physics_diverges_stops_alone_and_the_fleet_exits_1(tmp_path: Path) -> None:
    # instances 50 and 51 in one worker: API links send to 14590 and 14591
    proc = subprocess.Popen([*sitl_command(),
                             "--count", "2", "--first-instance", "50", "--workers", "1",
                             "--inject-fault", "52@4", "--duration", "10", "--record", str(tmp_path / "f.mcap")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    healthy = mavutil_connection("udpin:127.0.0.1:14590")
    faulty = mavutil_connection("udpin:127.0.0.1:14591")
    texts, healthy_beats_after = [], 0
    deadline = time.monotonic() + 30
    fault_seen_at = None
    while proc.poll() is None and time.monotonic() < deadline:
        m = faulty.recv_match(type="STATUSTEXT", blocking=True, timeout=0.05)
        if m is not None:
            texts.append((m.severity, m.text))
            if "internal error" in m.text and fault_seen_at is None:
                fault_seen_at = time.monotonic()
        hb = healthy.recv_match(type="HEARTBEAT", blocking=True, timeout=0.05)
        if hb is not None and fault_seen_at is not None and time.monotonic() - fault_seen_at > 1.0:
            healthy_beats_after += 1
    out, err = proc.communicate(timeout=30)
    healthy.close()
    faulty.close()
    assert proc.returncode == 1, out + err
    assert "vehicle 52 stopped" in err and "SimulationDiverged" in err and "the other vehicles fly on" in err
    assert any(sev == M.MAV_SEVERITY_EMERGENCY and "Vehicle stopped" in text for sev, text in texts), texts
    assert healthy_beats_after >= 3, "vehicle 51 did not fly on after 52's fault"
    from mavfleet.logs.reader import LogReader

    events = [m.json()["message"] for m in LogReader(tmp_path / "f.mcap").messages(lambda t: t == "/vehicle52/events")]
    assert any("Vehicle stopped: internal error" in e for e in events)


def test_a_log_that_exists_is_never_truncated(tmp_path: Path) -> None:
    log = tmp_path / "other-fleet.mcap"
    log.write_bytes(b"another fleet's precious log")
    done = sitl("--first-instance", "53", "--duration", "1", "--record", str(log))
    assert done.returncode == 2 and "the file exists" in done.stderr and "--force" in done.stderr
    assert log.read_bytes() == b"another fleet's precious log"


def test_a_port_in_use_fails_fast_and_touches_no_log(tmp_path: Path) -> None:
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 14580 + 54))  # instance 54's own API port
    log = tmp_path / "new.mcap"
    try:
        t0 = time.monotonic()
        done = sitl("--first-instance", "54", "--duration", "5", "--record", str(log))
        took = time.monotonic() - t0
    finally:
        busy.close()
    assert done.returncode == 2 and "14634" in done.stderr, done.stderr
    assert not log.exists() and "vehicles running" not in done.stdout, done.stdout
    assert took < 20, f"{took:.0f} s to report a port in use"


@pytest.mark.slow
def test_a_full_disk_stops_the_recording_not_the_fleet_and_signals_still_stop_it() -> None:
    proc = subprocess.Popen([*sitl_command(),
                             "--first-instance", "55", "--record", "/dev/full", "--force"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    m = mavutil_connection("udpin:127.0.0.1:14595")
    try:
        assert m.wait_heartbeat(timeout=20) is not None
        time.sleep(3.0)  # the first chunk (1 s of log) fails to write
        assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None  # flying on
    finally:
        m.close()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)  # a signal still stops it
    assert "recording stopped" in err and "No space left on device" in err, err
    assert "log written" not in out
    assert proc.returncode == 1, out + err


def spawned_children(pid: int) -> list[int]:
    """pid's multiprocessing children (its workers, then its recorder: the fleet starts it after them), oldest
    first; multiprocessing's resource tracker is not one of them."""
    children = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"spawn_main" in cmdline:  # ppid; fields[19] is the start time
            children.append((int(fields[19]), int(stat.parent.name)))
    return [child for _, child in sorted(children)]


def youngest_child(pid: int) -> int:
    """The child process of pid started last (the fleet starts its recorder after its workers)."""
    return spawned_children(pid)[-1]


def recorded_fleet(log: Path, first: int, *more: str) -> subprocess.Popen:
    """A 2-vehicle fleet, one vehicle a worker, recording to `log`, in a process group of its own; returns once
    its first chunks are in the file."""
    proc = subprocess.Popen([*sitl_command(), "--first-instance", str(first), "--count", "2",
                             "--workers", "2", "--record", str(log), *more],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 30
    while not (log.exists() and log.stat().st_size > 100_000) and time.monotonic() < deadline:
        time.sleep(0.2)
    return proc


def last_state_s(log: Path, sysid: int) -> float:
    from mavfleet.logs.reader import read_messages

    return max(m.log_time_ns for m in read_messages(log, topics=lambda t: t == f"/vehicle{sysid}/state")) * 1e-9


def test_a_dead_worker_leaves_the_survivors_recorded_to_the_end_and_a_complete_log(tmp_path: Path) -> None:
    log = tmp_path / "dead-worker.mcap"
    proc = recorded_fleet(log, 61)
    try:
        first_worker = spawned_children(proc.pid)[0]  # vehicle 62's
        os.kill(first_worker, signal.SIGKILL)
        time.sleep(5.0)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    assert "died with exit code -9" in err and proc.returncode == 1, out + err
    assert f"log written to {log}" in out and "incomplete" not in out + err, out + err
    from mavfleet.logs.reader import LogReader

    reader = LogReader(log)
    assert sum(1 for _ in reader.messages()) > 1000 and reader.report.complete  # a summary, every chunk indexed
    assert last_state_s(log, 63) > last_state_s(log, 62) + 4.0  # the survivor was recorded to the end


def test_sigterm_or_sighup_to_the_process_group_is_a_requested_stop_with_a_complete_log(tmp_path: Path) -> None:
    for sig, first in ((signal.SIGTERM, 64), (signal.SIGHUP, 66)):
        log = tmp_path / f"{sig.name}.mcap"
        proc = recorded_fleet(log, first)
        os.killpg(proc.pid, sig)  # as systemd's stop, or a closed terminal, signals every process of the group
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and f"stopped ({sig.name})" in out and "died" not in err, out + err
        from mavfleet.logs.reader import LogReader

        reader = LogReader(log)
        assert sum(1 for _ in reader.messages()) > 1000 and reader.report.complete, (out, err)


@pytest.mark.slow
def test_a_killed_recorder_is_said_at_once_and_the_fleet_flies_on_and_still_stops(tmp_path: Path) -> None:
    log = tmp_path / "k.mcap"
    proc = subprocess.Popen([*sitl_command(),
                             "--first-instance", "57", "--count", "2", "--record", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    m = mavutil_connection("udpin:127.0.0.1:14597")
    try:
        assert m.wait_heartbeat(timeout=20) is not None
        deadline = time.monotonic() + 20
        while not (log.exists() and log.stat().st_size > 100_000) and time.monotonic() < deadline:
            time.sleep(0.2)  # its first chunks are in the file
        os.kill(youngest_child(proc.pid), signal.SIGKILL)
        time.sleep(4.0)  # a worker's second of chunks fills a pipe nobody reads any more
        assert m.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None  # flying on
    finally:
        m.close()
    proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    out, err = proc.communicate(timeout=60)
    took = time.monotonic() - t0
    assert "the recorder died (exit code -9)" in err and "logs recover" in err, err
    assert proc.returncode == 1 and "the log is incomplete" in out and "vehicle ended" not in out, out + err
    assert took < 8, f"{took:.1f} s to stop: a worker waited on its chunks"
    from mavfleet.logs.reader import LogReader

    reader = LogReader(log)
    readable = sum(1 for _ in reader.messages())
    assert not reader.report.complete and readable > 1000  # readable up to where the recorder stopped


def test_bad_ports_are_one_line_naming_the_option() -> None:
    done = sitl("--tcp", "70000", "--duration", "1")
    assert done.returncode == 2 and "--tcp 70000" in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_ctrl_c_ends_every_command_with_one_line_and_130(tmp_path: Path) -> None:
    # each is interrupted once it is flying: the fleet once it says its vehicles run, the run once its mission starts
    for args, ready in (
        (["sitl", "--gcs-port", str(TEST_GCS_PORT), "--first-instance", "56"], "vehicles running"),
        (["run", "paper"], "mission starts"),
    ):
        proc = subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
        seen = b""  # unbuffered, byte by byte: select() then sees all that is unread
        deadline = time.monotonic() + 30
        while ready.encode() not in seen:
            assert select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))[0], (args, seen)
            byte = proc.stdout.read(1)
            assert byte, (args, seen, proc.stderr.read())
            seen += byte
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        out, err = (b.decode() for b in proc.communicate(timeout=30))
        assert proc.returncode == 130, (args, out, err)
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
