"""What a running fleet says of its pace: a worker that falls behind its schedule is named once, with what helps."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from mavfleet.sitl.fleet import FleetOutput, run_fleet
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.tools.bench.fleet import gcs_sink


def _fly(tmp_path: Path, speed: float, duration_s: float) -> str:
    sink = gcs_sink()
    try:
        cfg = FleetConfig(count=2, speed=speed, first_instance=210, gcs_remote_port=sink.getsockname()[1],
                          report_period_s=0.5, state_dir=str(tmp_path), strict_handlers=True)  # fmt: skip
        out = io.StringIO()
        assert run_fleet(cfg, duration_s, FleetOutput.to_streams("mavfleet sitl", out, out)) == 0
        return out.getvalue()
    finally:
        sink.close()


@pytest.mark.slow
def test_a_fleet_asked_for_more_speed_than_its_cores_give_says_once_that_it_runs_behind(tmp_path: Path) -> None:
    said = _fly(tmp_path, speed=100.0, duration_s=60.0)  # one vehicle a worker runs at some 50x, not 100x
    reports = [line for line in said.splitlines() if line.startswith("[worker ")]
    assert len(reports) >= 2
    behind = [line for line in said.splitlines() if "runs behind its schedule" in line]
    assert len(behind) == 1, said
    assert "100x asked" in behind[0] and "a lower physics rate (500 Hz)" in behind[0]
    # what a vehicle costs, measured over the window: the worker runs CPU-bound, so its own speed is about what
    # the cost allows one vehicle on one core
    found = re.search(r"its vehicle costs (\d+) ms of CPU per simulated second: a core keeps about (\d+) at 1x, "
                      r"or this one at up to ([\d.]+)x", behind[0])  # fmt: skip
    assert found, behind[0]
    cost_ms, at_1x, up_to = int(found[1]), int(found[2]), float(found[3])
    achieved = float(re.search(r"\(([\d.]+)x real time", behind[0])[1])
    # the message rounds the cost it prints but counts the vehicles from the cost it measured
    assert cost_ms > 0 and int(1000 / (cost_ms + 0.5)) <= at_1x <= int(1000 / (cost_ms - 0.5)), behind[0]
    assert 0.5 * achieved < up_to < 2.0 * achieved, behind[0]


def test_a_fleet_that_keeps_its_schedule_says_nothing_of_it(tmp_path: Path) -> None:
    said = _fly(tmp_path, speed=1.0, duration_s=2.0)
    assert sum(line.startswith("[worker ") for line in said.splitlines()) >= 2
    assert "behind" not in said, said
