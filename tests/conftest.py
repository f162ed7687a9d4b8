"""Shared fixtures: every flight test flies real JSBSim physics under the real autopilot."""

from __future__ import annotations

import os
import sys
import threading
import traceback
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


def pytest_unconfigure(config: pytest.Config) -> None:
    """A thread a test left running keeps the interpreter from exiting after the summary, and CI waits for it until
    its time is up: name the threads with where they are, and end the run failed instead."""
    left = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    for t in left:
        t.join(5.0)
    left = [t for t in left if t.is_alive()]
    if not left:
        return
    frames = sys._current_frames()
    sys.stderr.write(f"\n{len(left)} thread(s) a test started still run after the session:\n")
    for t in left:
        stack = "".join(traceback.format_stack(frames[t.ident])) if t.ident in frames else "  (no stack)\n"
        sys.stderr.write(f"thread {t.name!r}:\n{stack}")
    sys.stderr.flush()
    sys.stdout.flush()
    os._exit(3)


@pytest.fixture(params=["quad_x", "quad_250"])
def airframe(request: pytest.FixtureRequest) -> str:
    return request.param


@pytest.fixture(scope="session")
def paper_run():
    """The paper mission as `mavfleet run paper` flies it (the shipped paper.toml, in lockstep), flown once for
    the tests that read its result: about 13 s of flight each time it was flown again."""
    from mavfleet.tools.scenario import bundled_scenarios, load_scenario
    from tests.strict import run_lockstep

    return run_lockstep(load_scenario(bundled_scenarios()["paper"]))
