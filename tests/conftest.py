"""Shared flight helpers: every test flies real JSBSim physics under the real autopilot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot import FlightMode
from tools.sim_vehicle import SimVehicle


def hovering(airframe: str = "quad_x", altitude_m: float = 5.0, settle_s: float = 3.0, **kw) -> SimVehicle:  # noqa: ANN003
    """A vehicle that took off and holds altitude_m above home."""
    v = SimVehicle(airframe, **kw)
    v.wait_ready()
    v.arm()
    v.takeoff(altitude_m)
    v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=30.0)
    v.run(settle_s)
    return v


def window(v: SimVehicle, t_from: float) -> dict[str, np.ndarray]:
    """The trace from simulation time t_from on."""
    a = v.trace.arrays()
    m = a["t"] >= t_from - 1e-9
    return {k: x[m] for k, x in a.items()}


def settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """First time after which |err| stays within band (inf if it never does)."""
    outside = np.nonzero(np.abs(err) > band)[0]
    if len(outside) == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return math.inf
    return float(t[outside[-1] + 1])


@pytest.fixture(params=["quad_x", "quad_250"])
def airframe(request: pytest.FixtureRequest) -> str:
    return request.param
