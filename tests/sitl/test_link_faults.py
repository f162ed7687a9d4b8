"""Links that lose and delay frames on purpose (sim.link_* in scenarios, --link-* for a live fleet)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink import MemoryLink
from mavfleet.autopilot.mavlink.stream_sets import ONBOARD_HZ
from mavfleet.sitl.link_faults import ImpairedLink, LinkFaults
from mavfleet.tools.scenario import ScenarioError, load_scenario
from tests.interop.conftest import fleet_process, mavutil_connection, sitl_command
from tests.strict import run_lockstep

SHORT = Path(__file__).parents[1] / "scenarios" / "short.toml"
TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"


class Clock:
    def __init__(self) -> None:
        self.us = 0

    def __call__(self) -> int:
        return self.us


def test_loss_is_the_asked_fraction_both_ways_and_seeded() -> None:
    def run(seed: int) -> tuple[int, int, list[bytes]]:
        a, b = MemoryLink.pair()
        clock = Clock()
        link = ImpairedLink(a, LinkFaults(loss=0.3), seed, clock)
        got_out, got_in = [], []
        for i in range(5000):
            link.send(b"o%d" % i)
            b.send(b"i%d" % i)
            got_in += link.receive()
            got_out += b.receive()
            clock.us += 4000
        return len(got_out), len(got_in), got_out

    n_out, n_in, frames = run(1)
    for n in (n_out, n_in):  # 3500 +- 3 sigma (32)
        assert abs(n - 3500) < 100
    assert run(1)[2] == frames and run(2)[2] != frames


def test_delay_is_latency_plus_up_to_jitter_on_the_simulation_clock() -> None:
    a, b = MemoryLink.pair()
    clock = Clock()
    link = ImpairedLink(a, LinkFaults(latency_ms=50, jitter_ms=20), 3, clock)
    sent_at: dict[bytes, int] = {}
    delays = []
    for i in range(2000):
        data = b"%d" % i
        sent_at[data] = clock.us
        link.send(data)
        link.receive()  # the vehicle's tick flushes what is due
        for d in b.receive():
            delays.append(clock.us - sent_at[d])
        clock.us += 1000
    delays = np.asarray(delays)
    assert len(delays) > 1900
    assert delays.min() >= 50_000 and delays.max() <= 71_000  # ticks of 1 ms
    assert 55_000 < np.median(delays) < 65_000  # uniform jitter: the middle near 60 ms


def test_bad_link_fault_values_name_the_key() -> None:
    with pytest.raises(ValueError, match=r"link_loss = 1.5"):
        LinkFaults(loss=1.5)
    with pytest.raises(ScenarioError, match=r"sim.link_latency_ms = -1"):
        load_scenario(SHORT, ["sim.link_latency_ms=-1"])
    done = subprocess.run([*sitl_command(),
                           "--link-loss", "2", "--duration", "1"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and "link_loss = 2" in done.stderr and "Traceback" not in done.stderr


def test_a_lossy_lockstep_formation_flies_on_and_is_deterministic() -> None:
    scenario = load_scenario(TINY, ["sim.link_loss=0.2", "sim.link_latency_ms=10", "sim.link_jitter_ms=10"])
    a, b = run_lockstep(scenario), run_lockstep(scenario)
    assert a.stream_sha256 == b.stream_sha256
    assert any("vehicle 2: landed and disarmed" in line for line in a.log), a.log
    clean = run_lockstep(load_scenario(TINY))
    assert a.stream_sha256 != clean.stream_sha256
    v2 = a.followers[1].whole
    assert v2.rms_x_m < 0.2 and v2.rms_y_m < 0.2, v2  # degraded, still a formation


def test_a_live_fleet_loses_the_asked_share_of_its_frames(tmp_path: Path) -> None:
    with fleet_process(tmp_path, "--first-instance", "70", "--link-loss", "0.3"):
        m = mavutil_connection("udpin:127.0.0.1:14610")
        try:
            assert m.wait_heartbeat(timeout=10) is not None
            t0, n = time.monotonic(), 0
            while time.monotonic() - t0 < 4.0:
                if m.recv_match(type="ATTITUDE", blocking=True, timeout=0.5) is not None:
                    n += 1
        finally:
            m.close()
    expected = 4.0 * ONBOARD_HZ[M.MAVLINK_MSG_ID_ATTITUDE]  # PX4's onboard rate on the API link: 100 Hz
    assert 0.5 * expected < n < 0.85 * expected, n
