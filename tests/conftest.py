"""Shared fixtures: every flight test flies real JSBSim physics under the real autopilot."""

from __future__ import annotations

import pytest


@pytest.fixture(params=["quad_x", "quad_250"])
def airframe(request: pytest.FixtureRequest) -> str:
    return request.param
