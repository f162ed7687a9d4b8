"""A real `mavfleet sitl` process on loopback, for real MAVLink clients to talk to."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil


class Fleet:
    def __init__(self, proc: subprocess.Popen, log_path: Path, speed: float) -> None:
        self.proc, self.log_path, self.speed = proc, log_path, speed

    def output(self) -> str:
        return self.log_path.read_text()

    def sim_seconds(self, wall_s: float) -> float:
        return wall_s * self.speed

    def wall(self, sim_s: float) -> float:
        """Wall seconds for sim_s of simulation (plus a margin for slow machines)."""
        return sim_s / self.speed * 1.5 + 2.0


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every test here runs real third-party clients against live fleets on loopback: marked `interop`, so that
    `pytest -m "not interop"` runs the in-process part alone."""
    here = Path(__file__).parent
    for item in items:
        if Path(item.path).is_relative_to(here):
            item.add_marker(pytest.mark.interop)


# The suite's fleets keep off the ports a user's own PX4 SITL, ground station or fleet use (14540+, 14550): each
# test gives its fleet a --first-instance of its own, and every fleet's GCS link sends here, not to 14550.
TEST_GCS_PORT = 19550


def sitl_command(*args: str) -> list[str]:
    """`mavfleet sitl ARGS` as the tests start it: handlers strict, the GCS link on the suite's own port."""
    return [sys.executable, "-m", "mavfleet.tools.cli", "sitl", "--strict-handlers", "--gcs-port", str(TEST_GCS_PORT),
            *args]  # fmt: skip


@contextlib.contextmanager
def fleet_process(tmp_path: Path, *args: str, speed: float = 1.0) -> Iterator[Fleet]:
    """A fleet on the test's own instances: args must say --first-instance (a scenario's ids 1..N otherwise take
    instances 0.., a user's)."""
    assert "--first-instance" in args, "a test's fleet takes instances of its own (--first-instance)"
    tmp_path.mkdir(parents=True, exist_ok=True)
    log_path = tmp_path / "fleet.log"
    log = log_path.open("w")
    cmd = [*sitl_command("--speed", str(speed)), *args]
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    fleet = Fleet(proc, log_path, speed)
    try:
        deadline = time.monotonic() + 30
        while " vehicles running" not in fleet.output():  # every worker built its vehicles and started them
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"fleet did not start:\n{fleet.output()}")
            time.sleep(0.05)
        yield fleet
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        log.close()


@pytest.fixture
def wait_for():
    def wait(predicate, timeout_s: float, what: str, poll_s: float = 0.1):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(poll_s)
        raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")

    return wait


def mavutil_connection(url: str) -> mavutil.mavfile:
    return mavutil.mavlink_connection(url, source_system=250, dialect="common")
