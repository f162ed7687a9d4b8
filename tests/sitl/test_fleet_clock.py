"""A live fleet keeps one clock: every vehicle's time shows the same instant, even after one worker stalls.

A formation flown across two workers is only in step if their vehicles' clocks agree: the daemon starts each
agent's mission from its own vehicle's clock, and the figures compare the vehicles at the same simulated time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavfleet.logs.ports import api_remote_port
from tests.interop.conftest import sitl_command

FIRST_INSTANCE = 244
STALL_S = 1.5  # longer than any catch-up: a worker this late moves the fleet's schedule
AGREE_MS = 100.0  # two vehicles' clocks, each read from its latest ATTITUDE (streamed on the API link)


def _workers(parent: int) -> list[int]:
    """The fleet's worker processes (children started by multiprocessing's spawn, not its resource tracker)."""
    found = []
    for task in Path(f"/proc/{parent}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"spawn_main" in cmdline:
                found.append(int(child))
    return found


def _clocks(links: list, seconds: float) -> list[float]:
    """Each link's vehicle time (ms) from its latest ATTITUDE, after reading for `seconds` of wall time."""
    latest = [float("nan")] * len(links)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for i, link in enumerate(links):
            while (m := link.recv_match(type="ATTITUDE", blocking=False)) is not None:
                latest[i] = m.time_boot_ms
        time.sleep(0.002)
    return latest


@pytest.mark.slow
def test_a_worker_that_stalls_holds_every_worker_back_so_the_vehicles_clocks_stay_together(tmp_path: Path) -> None:
    links = [mavutil.mavlink_connection(f"udpin:127.0.0.1:{api_remote_port(i)}", source_system=250)
             for i in (FIRST_INSTANCE, FIRST_INSTANCE + 1)]  # fmt: skip
    fleet = subprocess.Popen(
        [*sitl_command("--count", "2", "--workers", "2"),
         "--first-instance", str(FIRST_INSTANCE), "--state-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        for link in links:
            assert link.wait_heartbeat(timeout=60) is not None, "no heartbeat from the fleet"
        before = _clocks(links, 1.0)
        assert abs(before[0] - before[1]) < AGREE_MS, before
        workers = _workers(fleet.pid)
        assert len(workers) == 2, workers
        os.kill(workers[0], signal.SIGSTOP)  # as a busy host or a debugger would stall it
        time.sleep(STALL_S)
        os.kill(workers[0], signal.SIGCONT)
        after = _clocks(links, 2.0)
        assert abs(after[0] - after[1]) < AGREE_MS, (
            f"the vehicles' clocks differ by {abs(after[0] - after[1]):.0f} ms after one worker stalled "
            f"{STALL_S} s ({after})"
        )
    finally:
        fleet.send_signal(signal.SIGTERM)  # a requested stop: exit 0
        out, _ = fleet.communicate(timeout=60)
        for link in links:
            link.close()
    assert fleet.returncode == 0, out
