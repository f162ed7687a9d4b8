"""Straight-line trajectories for the auto modes: smooth start, cruise, smooth stop.

The speed ramps follow a half cosine, so acceleration rises and falls smoothly (bounded
jerk, as PX4's jerk-limited trajectories) and never exceeds the limit. They end at rest,
so waypoints are reached with zero speed (Benini et al. 2012, sec. 3.2).
"""

from __future__ import annotations

import math

from mavfleet.autopilot.mathutil import Vec3


class LineTrajectory:
    """From start to end (NED, m) at up to speed_m_s, acceleration at most accel_m_s2; t in seconds."""

    def __init__(self, start: Vec3, end: Vec3, speed_m_s: float, accel_m_s2: float, t0_s: float) -> None:
        if not (speed_m_s > 0 and accel_m_s2 > 0):
            raise ValueError(f"trajectory speed and acceleration must be > 0, got {speed_m_s!r}, {accel_m_s2!r}")
        self.start, self.end, self.t0 = start, end, t0_s
        d = [end[i] - start[i] for i in range(3)]
        self.length = math.sqrt(sum(c * c for c in d))
        self.dir = tuple(c / self.length for c in d) if self.length > 1e-9 else (0.0, 0.0, 0.0)
        # a ramp to speed v takes v*pi/(2a) and covers half of v times that
        v = min(speed_m_s, math.sqrt(2.0 * accel_m_s2 * self.length / math.pi)) if self.length > 1e-9 else 0.0
        self.v = v
        self.t_ramp = v * math.pi / (2.0 * accel_m_s2) if v > 0 else 0.0
        d_ramp = 0.5 * v * self.t_ramp
        self.t_cruise = (self.length - 2.0 * d_ramp) / v if v > 0 else 0.0
        self.duration = 2.0 * self.t_ramp + self.t_cruise

    def _ramp(self, t: float) -> tuple[float, float, float]:
        """Distance, speed, acceleration t seconds into the speed-up ramp."""
        v, tr = self.v, self.t_ramp
        w = math.pi / tr
        return 0.5 * v * (t - math.sin(w * t) / w), 0.5 * v * (1.0 - math.cos(w * t)), 0.5 * v * w * math.sin(w * t)

    def sample(self, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """Position, velocity, acceleration at time t_s."""
        t = t_s - self.t0
        tr, tc = self.t_ramp, self.t_cruise
        if t <= 0 or self.v == 0:
            s, sd, sdd = 0.0, 0.0, 0.0
        elif t < tr:
            s, sd, sdd = self._ramp(t)
        elif t < tr + tc:
            s, sd, sdd = 0.5 * self.v * tr + self.v * (t - tr), self.v, 0.0
        elif t < self.duration:
            s, sd, sdd = self._ramp(self.duration - t)
            s, sdd = self.length - s, -sdd
        else:
            s, sd, sdd = self.length, 0.0, 0.0
        u = self.dir
        st = self.start
        return (
            (st[0] + u[0] * s, st[1] + u[1] * s, st[2] + u[2] * s),
            (u[0] * sd, u[1] * sd, u[2] * sd),
            (u[0] * sdd, u[1] * sdd, u[2] * sdd),
        )

    def done(self, t_s: float) -> bool:
        return t_s - self.t0 >= self.duration
