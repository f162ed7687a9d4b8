"""MAVProxy, run without a terminal, on the GCS port of a two-vehicle fleet (the suite's own, not 14550)."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mavfleet.autopilot.params import PARAMS
from tests.interop.conftest import TEST_GCS_PORT, fleet_process

FIRST = 130  # sysids 131 and 132, their GCS links on the suite's own port


class MavProxy:
    """MAVProxy fed commands on stdin, its console read line by line."""

    def __init__(self, cwd: Path) -> None:
        exe = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
        self.proc = subprocess.Popen(
            [sys.executable, exe, f"--master=udpin:127.0.0.1:{TEST_GCS_PORT}", "--nowait", "--source-system=245"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            cwd=cwd,
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float, start: int = 0) -> int:
        """Index of the first console line from `start` on containing text."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for i in range(start, len(self.lines)):
                if text in self.lines[i]:
                    return i
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {text!r}; console:\n" + "\n".join(self.lines[-40:]))

    def close(self) -> None:
        """Ctrl-C, as at its console: MAVProxy ends on SIGINT in a fraction of a second, where it let SIGTERM and
        `exit` on its stdin pass for 10 s and more (the test's teardown waited them out, then killed it)."""
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture
def mavproxy(tmp_path: Path):
    with fleet_process(tmp_path, "--count", "2", "--first-instance", str(FIRST), speed=2.0) as fleet:
        mp = MavProxy(tmp_path)
        try:
            yield fleet, mp
        finally:
            mp.close()


def test_mavproxy_sees_both_vehicles_arms_takes_off_and_lands_one(mavproxy) -> None:
    fleet, mp = mavproxy
    mp.expect(f"Detected vehicle {FIRST + 1}:1", 15)
    mp.expect(f"Detected vehicle {FIRST + 2}:1", 15)
    mp.expect(f"Received {len(PARAMS)} parameters", 30)  # MAVProxy downloads the whole parameter table
    mp.send(f"vehicle {FIRST + 1}")
    mp.send("mode")
    i = mp.expect("Available modes:", 10)
    for name in ("POSCTL", "LOITER", "MISSION", "RTL", "LAND", "OFFBOARD", "TAKEOFF"):
        assert name in mp.lines[i]
    i = mp.expect("LOITER>", 10)  # the prompt shows PX4's mode name
    mp.send("arm throttle")
    i = mp.expect("COMPONENT_ARM_DISARM: ACCEPTED", 10, i)
    mp.expect("ARMED", 10, i)
    # MAVProxy's `mode NAME` passes pymavlink's PX4 mode tuple where a float goes (a
    # MAVProxy/pymavlink bug with any PX4); DO_SET_MODE sent with `long` is what works
    mp.send("long DO_SET_MODE 1 4 2")  # PX4 AUTO.TAKEOFF
    i = mp.expect("Mode TAKEOFF", 10, i)  # MAVProxy's own line, from the HEARTBEAT
    i = mp.expect("Mode LOITER", fleet.wall(10), i)  # the takeoff is complete: Hold
    mp.send("long DO_SET_MODE 1 4 6")  # PX4 AUTO.LAND
    mp.expect("Mode LAND", 10, i)  # MAVProxy may print it after the landing's own texts
    i = mp.expect("Landing detected", fleet.wall(15), i)
    mp.expect("DISARMED", fleet.wall(5), i)
