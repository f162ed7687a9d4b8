"""Shared fixtures: every flight test flies real JSBSim physics under the real autopilot."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def pytest_configure(config: pytest.Config) -> None:
    """In CI (MAVFLEET_TEST_INSTALLED=1) the tests must import the installed wheel, not this source tree."""
    if os.environ.get("MAVFLEET_TEST_INSTALLED") != "1":
        return
    import mavfleet.sitl

    where = Path(mavfleet.sitl.__file__).resolve()
    if where.parent == (REPO / "sitl").resolve():
        raise pytest.UsageError(f"mavfleet is imported from the source tree ({where}), not from the installed wheel")


@pytest.fixture(params=["quad_x", "quad_250"])
def airframe(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="session")
def paper_recording(tmp_path_factory):
    """The paper mission as `mavfleet run paper --record` flies it (the shipped paper.toml, in lockstep), flown
    once for the tests that read its result or its recording: about 13 s of flight each time it was flown again.
    (result, the recording's path)."""
    from mavfleet.logs.recorder import McapRecorder, run_metadata
    from mavfleet.tools.scenario import bundled_scenarios, load_scenario, scenario_metadata
    from tests.strict import run_lockstep

    scenario = load_scenario(bundled_scenarios()["paper"])
    path = tmp_path_factory.mktemp("paper") / "paper.mcap"
    recorder = McapRecorder(path, run_metadata("mavfleet run", scenario_metadata(scenario)), scenario.formation.origin)
    try:
        result = run_lockstep(scenario, recorder)
    finally:
        recorder.close()
    return result, path


@pytest.fixture(scope="session")
def paper_run(paper_recording):
    """The paper mission's RunResult (paper_recording)."""
    return paper_recording[0]
