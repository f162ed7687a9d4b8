"""Disturbances of the simulated world on one vehicle: a force at its CG for a while (a push, a kick).

Times count from the moment the vehicle armed, so a disturbance lands at the same point of a
flight in lockstep and in a live fleet (a formation's mission starts within a second of its last
vehicle arming). Forces are in the local NED frame, newtons.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
IMPULSE_DURATION_S = 0.1  # an impulse is delivered as a constant force over this long


@dataclass(frozen=True)
class Disturbance:
    """A force (N, local NED) at the vehicle's CG from start_s for duration_s (s after arming)."""

    start_s: float
    duration_s: float
    force_ned_n: Vec3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"disturbance start {self.start_s!r} s: must be a number >= 0 (s after arming)")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"disturbance duration {self.duration_s!r} s: must be a number > 0")
        if len(self.force_ned_n) != 3 or not all(math.isfinite(f) for f in self.force_ned_n):
            raise ValueError(f"disturbance force {self.force_ned_n!r}: must be three finite numbers (N)")

    @classmethod
    def impulse(cls, start_s: float, impulse_ned_n_s: Vec3, duration_s: float = IMPULSE_DURATION_S) -> Disturbance:
        """An impulse (N s, local NED) delivered as a constant force over duration_s."""
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"disturbance duration {duration_s!r} s: must be a number > 0")
        return cls(start_s, duration_s, tuple(j / duration_s for j in impulse_ned_n_s))  # type: ignore[arg-type]

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.start_s + self.duration_s


def force_at(disturbances: Sequence[Disturbance], t_s: float) -> Vec3:
    """The sum of the disturbances acting at t_s (s after arming), N, local NED."""
    n = e = d = 0.0
    for x in disturbances:
        if x.active(t_s):
            n, e, d = n + x.force_ned_n[0], e + x.force_ned_n[1], d + x.force_ned_n[2]
    return (n, e, d)
