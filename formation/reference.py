"""The leader's reference trajectory: waypoints joined by constant-speed ramps, with holds.

As the paper's phases (section 5): each leg names the waypoint, when the transit to it
starts and when it arrives; between legs the reference holds the last waypoint. Positions
are NED (m) in the daemon's shared frame, times in seconds of mission time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise


@dataclass(frozen=True)
class Leg:
    """Fly from the previous point to `to_ned_m`, leaving at depart_s and arriving at arrive_s."""

    to_ned_m: tuple[float, float, float]
    depart_s: float
    arrive_s: float
    name: str = ""

    def __post_init__(self) -> None:
        if len(self.to_ned_m) != 3 or not all(math.isfinite(c) for c in self.to_ned_m):
            raise ValueError(f"leg.to must be three finite numbers (N, E, D m), got {self.to_ned_m!r}")
        if not (math.isfinite(self.depart_s) and math.isfinite(self.arrive_s) and self.arrive_s > self.depart_s):
            raise ValueError(f"leg times must satisfy depart < arrive, got {self.depart_s!r} -> {self.arrive_s!r}")


@dataclass(frozen=True)
class Phase:
    """A stretch of mission time: a transit (kind "transit") or a hold ("hold"), seconds."""

    name: str
    start_s: float
    end_s: float
    kind: str


class Reference:
    """Position and velocity of the virtual leader V0 at any mission time."""

    def __init__(
        self,
        start_ned_m: tuple[float, float, float],
        legs: list[Leg],
        end_s: float | None = None,
        blend_s: float = 0.0,
    ) -> None:
        self.start = tuple(start_ned_m)
        self.blend_s = float(blend_s)
        self.legs = list(legs)
        last = self.legs[-1].arrive_s if self.legs else 0.0
        self.end_s = last if end_s is None else float(end_s)
        if not (math.isfinite(self.end_s) and self.end_s >= last):
            raise ValueError(f"end_s = {end_s!r}: must be at or after the last arrival ({last} s)")
        previous_end = -math.inf
        for i, leg in enumerate(self.legs):
            if not 0.0 <= self.blend_s <= (leg.arrive_s - leg.depart_s) / 2:
                raise ValueError(f"blend_s = {blend_s!r}: must be in [0, half the shortest leg] (leg {i})")
            if leg.depart_s < previous_end:
                raise ValueError(f"leg {i} departs at {leg.depart_s} s, before leg {i - 1} arrives ({previous_end} s)")
            previous_end = leg.arrive_s
        self._points = [self.start] + [leg.to_ned_m for leg in self.legs]

    @property
    def duration_s(self) -> float:
        return self.end_s

    def sample(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(position NED m, velocity NED m/s) at mission time t_s; holds before, between and after legs."""
        pos, vel, _ = self.sample_full(t_s)
        return pos, vel

    def sample_full(self, t_s: float):
        """(position m, velocity m/s, acceleration m/s^2), NED, at mission time t_s.

        With blend_s = 0 a leg is a ramp at constant speed (the paper's legs); with blend_s > 0
        the speed rises and falls linearly over blend_s at each end (same departure and arrival).
        """
        zero = (0.0, 0.0, 0.0)
        here = self.start
        for i, leg in enumerate(self.legs):
            origin = self._points[i]
            if t_s < leg.depart_s:
                return origin, zero, zero
            if t_s < leg.arrive_s:
                f, df, ddf = _profile(t_s - leg.depart_s, leg.arrive_s - leg.depart_s, self.blend_s)
                delta = [e - o for o, e in zip(origin, leg.to_ned_m, strict=True)]
                pos = tuple(o + f * d for o, d in zip(origin, delta, strict=True))
                return pos, tuple(df * d for d in delta), tuple(ddf * d for d in delta)
            here = leg.to_ned_m
        return here, zero, zero

    def plan(self, t_s: float, horizon: int, ts_s: float) -> list[tuple[float, float]]:
        """V0's moves over the horizon: horizontal displacement (N, E m) in each of the next Ts."""
        points = [self.sample(t_s + h * ts_s)[0] for h in range(horizon + 1)]
        return [(b[0] - a[0], b[1] - a[1]) for a, b in pairwise(points)]

    def heading(self, t_s: float) -> float:
        """Heading (rad from north) of the horizontal leg being flown, else of the next one, else of the last."""
        heading = 0.0
        for i, leg in enumerate(self.legs):
            origin = self._points[i]
            dn, de = leg.to_ned_m[0] - origin[0], leg.to_ned_m[1] - origin[1]
            if math.hypot(dn, de) < 1e-6:
                continue
            heading = math.atan2(de, dn)
            if t_s < leg.arrive_s:
                return heading
        return heading

    def phases(self) -> list[Phase]:
        """The mission cut into transits and holds, T1, T2, ... in time order.

        Every second of the mission is in one phase, so the paper's list (T1...T9, then its
        T10 for the landing, skipping the hold before it) becomes T1...T12 for paper.toml.
        """
        out: list[Phase] = []
        t = 0.0
        for i, leg in enumerate(self.legs):
            if leg.depart_s > t:
                out.append(Phase(f"hold {self.legs[i - 1].name if i else 'start'}", t, leg.depart_s, "hold"))
            label = leg.name or f"leg {i}"
            out.append(Phase(f"to {label}", leg.depart_s, leg.arrive_s, "transit"))
            t = leg.arrive_s
        if self.end_s > t:
            out.append(Phase(f"hold {self.legs[-1].name}", t, self.end_s, "hold"))
        return [Phase(f"T{k + 1} {p.name}", p.start_s, p.end_s, p.kind) for k, p in enumerate(out)]

    def max_speed_m_s(self) -> float:
        return max(
            (
                math.dist(self._points[i], leg.to_ned_m) / (leg.arrive_s - leg.depart_s - self.blend_s)
                for i, leg in enumerate(self.legs)
            ),
            default=0.0,
        )


def _profile(t: float, span: float, blend: float) -> tuple[float, float, float]:
    """Fraction of a leg flown at time t into it, and its first and second derivatives (1/s, 1/s^2)."""
    if blend <= 0.0:
        return t / span, 1.0 / span, 0.0
    v = 1.0 / (span - blend)  # cruise rate; the blends accelerate at v / blend
    a = v / blend
    if t < blend:
        return 0.5 * a * t * t, a * t, a
    if t < span - blend:
        return 0.5 * a * blend * blend + v * (t - blend), v, 0.0
    r = span - t
    return 1.0 - 0.5 * a * r * r, a * r, -a
