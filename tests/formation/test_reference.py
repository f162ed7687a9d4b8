"""The leader's reference of the paper's section 5 mission."""

from __future__ import annotations

import pytest

from mavfleet.formation.reference import Leg, Reference


def paper_reference() -> Reference:
    """20 m x 10 m rectangle at 5 m: T1 takeoff to WP1 (0-20 s), holds, legs 30-50, 70-80, 100-120, 135-145."""
    wp1, wp2, wp3, wp4 = (0.0, 0.0, -5.0), (20.0, 0.0, -5.0), (20.0, 10.0, -5.0), (0.0, 10.0, -5.0)
    return Reference(
        (0.0, 0.0, 0.0),
        [Leg(wp1, 0.0, 20.0), Leg(wp2, 30.0, 50.0), Leg(wp3, 70.0, 80.0), Leg(wp4, 100.0, 120.0),
         Leg(wp1, 135.0, 145.0), Leg((0.0, 0.0, 0.0), 160.0, 175.0)],
    )  # fmt: skip


def test_paper_schedule_holds_and_ramps() -> None:
    ref = paper_reference()
    assert ref.sample(25.0) == ((0.0, 0.0, -5.0), (0.0, 0.0, 0.0))  # hold at WP1
    pos, vel = ref.sample(40.0)  # halfway WP1 -> WP2 at constant speed
    assert pos == pytest.approx((10.0, 0.0, -5.0)) and vel == pytest.approx((1.0, 0.0, 0.0))
    assert ref.sample(90.0)[0] == pytest.approx((20.0, 10.0, -5.0))
    assert ref.sample(140.0)[1] == pytest.approx((0.0, -1.0, 0.0))  # WP4 -> WP1: 10 m west in 10 s
    assert ref.sample(200.0) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert ref.duration_s == 175.0
    assert ref.max_speed_m_s() == pytest.approx(1.0)


def test_overlapping_legs_and_bad_times_are_refused() -> None:
    with pytest.raises(ValueError, match="leg 1 departs at 10.0 s, before leg 0 arrives"):
        Reference((0, 0, 0), [Leg((1.0, 0.0, 0.0), 0.0, 20.0), Leg((2.0, 0.0, 0.0), 10.0, 30.0)])
    with pytest.raises(ValueError, match="depart < arrive"):
        Leg((1.0, 0.0, 0.0), 5.0, 5.0)


def test_blended_legs_keep_their_times_and_ramp_the_speed() -> None:
    ref = Reference((0.0, 0.0, -5.0), [Leg((20.0, 0.0, -5.0), 10.0, 30.0, "WP2")], blend_s=2.0)
    assert ref.sample(10.0)[0] == (0.0, 0.0, -5.0) and ref.sample(30.0)[0] == (20.0, 0.0, -5.0)
    pos, vel, acc = ref.sample_full(11.0)  # halfway through the first blend
    cruise = 20.0 / 18.0
    assert abs(vel[0] - cruise / 2) < 1e-9 and abs(acc[0] - cruise / 2.0) < 1e-9
    assert abs(ref.sample_full(20.0)[1][0] - cruise) < 1e-9 and ref.sample_full(20.0)[2] == (0.0, 0.0, 0.0)
    assert abs(ref.sample(20.0)[0][0] - 10.0) < 1e-9  # symmetric: halfway in space at halfway in time
    assert ref.max_speed_m_s() == cruise
