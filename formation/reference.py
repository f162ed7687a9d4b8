"""The leader's reference trajectory: waypoints joined by constant-speed ramps, with holds.

As the paper's T1...T10 (section 5): each leg names the waypoint, when the transit to it
starts and when it arrives; between legs the reference holds the last waypoint. Positions
are NED (m) in the daemon's shared frame, times in seconds of mission time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Leg:
    """Fly from the previous point to `to_ned_m`, leaving at depart_s and arriving at arrive_s."""

    to_ned_m: tuple[float, float, float]
    depart_s: float
    arrive_s: float

    def __post_init__(self) -> None:
        if len(self.to_ned_m) != 3 or not all(math.isfinite(c) for c in self.to_ned_m):
            raise ValueError(f"leg.to must be three finite numbers (N, E, D m), got {self.to_ned_m!r}")
        if not (math.isfinite(self.depart_s) and math.isfinite(self.arrive_s) and self.arrive_s > self.depart_s):
            raise ValueError(f"leg times must satisfy depart < arrive, got {self.depart_s!r} -> {self.arrive_s!r}")


class Reference:
    """Position and velocity of the virtual leader V0 at any mission time."""

    def __init__(self, start_ned_m: tuple[float, float, float], legs: list[Leg]) -> None:
        self.start = tuple(start_ned_m)
        self.legs = list(legs)
        previous_end = -math.inf
        for i, leg in enumerate(self.legs):
            if leg.depart_s < previous_end:
                raise ValueError(f"leg {i} departs at {leg.depart_s} s, before leg {i - 1} arrives ({previous_end} s)")
            previous_end = leg.arrive_s
        self._points = [self.start] + [leg.to_ned_m for leg in self.legs]

    @property
    def duration_s(self) -> float:
        return self.legs[-1].arrive_s if self.legs else 0.0

    def sample(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position NED m, velocity NED m/s) at mission time t_s; holds before, between and after legs."""
        here = self.start
        for i, leg in enumerate(self.legs):
            origin = self._points[i]
            if t_s < leg.depart_s:
                return origin, (0.0, 0.0, 0.0)
            if t_s < leg.arrive_s:
                span = leg.arrive_s - leg.depart_s
                f = (t_s - leg.depart_s) / span
                pos = tuple(o + f * (e - o) for o, e in zip(origin, leg.to_ned_m))
                vel = tuple((e - o) / span for o, e in zip(origin, leg.to_ned_m))
                return pos, vel  # type: ignore[return-value]
            here = leg.to_ned_m
        return here, (0.0, 0.0, 0.0)

    def max_speed_m_s(self) -> float:
        return max(
            (
                math.dist(self._points[i], leg.to_ned_m) / (leg.arrive_s - leg.depart_s)
                for i, leg in enumerate(self.legs)
            ),
            default=0.0,
        )
