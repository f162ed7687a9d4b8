"""The kick's reach bound in the formation bench: the least peak error any follower could keep.

The bench calls a target out of reach on this figure, so it must be right at its two ends and
in between, on a trace shaped as a kick (a step in velocity, then a return).
"""

import numpy as np

from mavfleet.tools.bench.formation import reach_bound

T = np.arange(0.0, 4.0, 0.02)
KICK_S = 1.0


def kicked_leader() -> np.ndarray:
    """East deviation of a leader kicked to 2 m/s at 1 s, braking at 4 m/s^2: peaks 0.5 m at 1.5 s."""
    s = np.clip(T - KICK_S, 0.0, 0.5)
    east = 2.0 * s - 2.0 * s**2
    return np.column_stack([np.zeros_like(T), east])


def test_a_follower_that_cannot_accelerate_keeps_the_whole_deviation():
    assert np.isclose(reach_bound(T, kicked_leader(), 0.0, 0.1), 0.5, atol=1e-3)


def test_an_unlimited_follower_without_latency_keeps_almost_nothing():
    assert reach_bound(T, kicked_leader(), 1e4, 0.0) < 0.05


def test_latency_and_a_lower_a_max_only_raise_the_bound():
    dev = kicked_leader()
    b = reach_bound(T, dev, 3.0, 0.1)
    assert reach_bound(T, dev, 3.0, 0.0) < b < reach_bound(T, dev, 3.0, 0.2)
    assert reach_bound(T, dev, 5.0, 0.1) < b

    # by hand: the follower covers 1.5 (t - t0)^2 from t0 = the kick, less up to two samples of
    # detection slack, plus 0.1 s latency
    def by_hand(t0: float) -> float:
        s = np.clip(T - KICK_S, 0.0, 0.5)
        return float(np.max(2 * s - 2 * s**2 - 1.5 * np.clip(T - t0, 0.0, None) ** 2))

    assert by_hand(1.06) - 1e-9 <= b <= by_hand(1.10) + 1e-9
