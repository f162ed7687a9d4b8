"""`mavfleet sitl --record`: one MCAP file with frames, truth and events, readable after SIGKILL."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from collections import Counter
from itertools import pairwise
from pathlib import Path

from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.logs.reader import read_messages
from tests.interop.conftest import fleet_process, mavutil_connection, sitl_command


def arm_and_take_off(port: int, sysid: int) -> None:
    m = mavutil_connection(f"udpin:127.0.0.1:{port}")
    try:
        assert m.wait_heartbeat(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # arming is refused until the estimator is ready
            m.mav.command_long_send(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
            if ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED:
                break
            time.sleep(0.3)
        m.mav.command_long_send(
            sysid, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, math.nan
        )
        m.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
    finally:
        m.close()


def test_record_has_frames_truth_and_events(tmp_path: Path) -> None:
    log = tmp_path / "fleet.mcap"
    with fleet_process(tmp_path, "--count", "2", "--first-instance", "132", "--record", str(log), speed=4.0):
        arm_and_take_off(14540 + 132, 133)
        time.sleep(2.0)
    with log.open("rb") as f:  # a clean stop writes the summary: a seeking reader works
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 1000
    topics = Counter(m.topic for m in read_messages(log))
    for sysid in (133, 134):
        for topic in ("state", "location", "pose", "events", "mavlink/api/out", "mavlink/gcs/out"):
            assert topics[f"/vehicle{sysid}/{topic}"] > 0, topic
    assert topics["/vehicle133/mavlink/api/in"] > 0  # what our client sent
    events = [m.json()["message"] for m in read_messages(log) if m.topic == "/vehicle133/events"]
    assert "Armed by external command" in events and any("AUTO.TAKEOFF" in e for e in events)
    states = [m.decode() for m in read_messages(log) if m.topic == "/vehicle133/state"]
    assert states[-1]["armed"] and min(s["position_ned_m"][2] for s in states) < -1.0  # it climbed
    gaps = {b["time_us"] - a["time_us"] for a, b in pairwise(states)}
    assert gaps == {4000}  # every control tick, in simulation time
    frame = next(m for m in read_messages(log) if m.topic == "/vehicle133/mavlink/api/out")
    parser = mavlink.MAVLink(None)
    assert parser.parse_buffer(frame.data)[0].get_srcSystem() == 133  # raw MAVLink 2 bytes, as sent


def test_record_survives_sigkill_up_to_its_last_second(tmp_path: Path) -> None:
    log = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [
            *sitl_command(),
            "--count",
            "1",
            "--first-instance",
            "9",
            "--record",
            str(log),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        deadline = time.monotonic() + 30
        while not (log.exists() and log.stat().st_size > 200_000):
            assert proc.poll() is None and time.monotonic() < deadline, "fleet did not start recording"
            time.sleep(0.2)
        time.sleep(3.0)
        last_state = max((m.log_time_ns for m in read_messages(log) if m.topic == "/vehicle10/state"), default=0)
        time.sleep(1.5)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    states = [m for m in read_messages(log) if m.topic == "/vehicle10/state"]
    assert states, "nothing readable after SIGKILL"
    # everything up to a second before the kill is there
    assert states[-1].log_time_ns >= last_state
    assert states[-1].decode()["time_us"] * 1000 == states[-1].log_time_ns
