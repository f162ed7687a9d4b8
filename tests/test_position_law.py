"""mathutil.hypot: CPython 3.11's math.hypot, compiled or not, to the bit."""

import math
import random
import sys

import numba
import pytest

from mavfleet.autopilot.mathutil import hypot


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
