"""The compiled position loop computes what its Python reads, to the bit, and its hypot is CPython 3.11's."""

import math
import random
import sys

import numba
import pytest

from mavfleet.autopilot.mathutil import hypot
from tests.autopilot.jit_cases import compiled_and_python

_CASES = """
import json, math, random, sys
from mavfleet.autopilot.control.position import PositionController
from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import TrajectorySetpoint

rng = random.Random(7)
pc = PositionController(ParameterStore())
out = []
for i in range(3000):
    g = lambda s=1.0: rng.gauss(0.0, s)
    free = lambda x: math.nan if rng.random() < 0.25 else x
    q = [g(), g(), g(), g()]
    n = math.sqrt(sum(c * c for c in q))
    est = Estimate(i, (g(5), g(5), g(5)), (g(2), g(2), g(2)), tuple(c / n for c in q), (g(), g(), g()), True,
                   rng.random() > 0.1)
    scale = 30.0 if rng.random() < 0.2 else 2.0  # now and then far off: speed, tilt and thrust limits
    sp = TrajectorySetpoint(tuple(free(g(scale)) for _ in range(3)), tuple(free(g()) for _ in range(3)),
                            tuple(free(g()) for _ in range(3)), free(g()), free(g()))
    if rng.random() < 0.02:
        pc.reset()
    pc.hover_thrust = 0.3 + 0.4 * rng.random()
    att = pc.update(sp, est, 0.02)
    out.append([*att.quaternion, att.thrust, att.yawspeed_ff_rad_s, *pc.integral.tolist()])
print(json.dumps([[x.hex() for x in row] for row in out]))
"""


def test_the_compiled_position_loop_is_its_python_to_the_bit() -> None:
    compiled, python = compiled_and_python(_CASES)
    assert len(compiled) == 3000
    assert compiled == python  # float.hex: every bit, NaN and the sign of zero included


def _pairs(n: int) -> list[tuple[float, float]]:
    rng = random.Random(3)
    specials = [0.0, -0.0, 1.0, 3.0, 4.0, math.inf, -math.inf, math.nan, 5e-324, 2.2250738585072014e-308,
                1e-310, 1.7976931348623157e308]  # fmt: skip
    pairs = [(a, b) for a in specials for b in specials]
    for _ in range(n):
        e = rng.randint(-330, 307)
        pairs.append(
            (
                rng.uniform(-10, 10) * 10.0**e,
                rng.uniform(-10, 10) * 10.0 ** min(307, max(-330, e + rng.randint(-20, 20))),
            )
        )
        pairs.append((rng.gauss(0.0, 3.0), rng.gauss(0.0, 3.0)))
    return pairs


def _same(a: float, b: float) -> bool:
    return a.hex() == b.hex() or (math.isnan(a) and math.isnan(b))


def test_the_compiled_hypot_is_its_python_to_the_bit() -> None:
    compiled = numba.njit(lambda x, y: hypot(x, y))
    assert all(_same(compiled(a, b), hypot(a, b)) for a, b in _pairs(20000))


@pytest.mark.skipif(sys.version_info[:2] != (3, 11), reason="CPython 3.12 computes math.hypot otherwise (fma)")
def test_hypot_is_cpython_311s_math_hypot_to_the_bit() -> None:
    assert all(_same(hypot(a, b), math.hypot(a, b)) for a, b in _pairs(100000))
