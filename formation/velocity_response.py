"""A vehicle's horizontal velocity response, identified online from the commands it was sent and the
velocities it reported: a first-order lag and a gain per axis.

Sampled at the agent's period Ts with the command c held over each period, a first-order response
with time constant tau and gain g is

    v_{k+1} = a v_k + (1 - a) g c_{k-1} + w,   a = exp(-Ts / tau),

with the command of the tick before (a command shows in the measured velocity a tick after it is
sent: the telemetry's and the estimator's delay; without it the fit lumps that delay into a lag
0.15-0.2 s too long) and w what a steady wind or a trim leaves. Per axis, recursive least squares fits [a, (1 - a) g, w]
to the samples where the vehicle has something to answer (its velocity is not already its
command, so the regressors carry information; a hover teaches nothing and is left out). The
estimate is used once it holds (`ready`): enough informative samples, a lag and a gain within
physical bounds; until then, and whenever it leaves them, the prior (the settings' fixed lag,
gain 1) stands.
"""

from __future__ import annotations

import math

import numpy as np

INFORMATIVE_M_S = 0.05  # |command - velocity| (m/s) below which a sample teaches nothing
TAU_BOUNDS_S = (0.05, 5.0)
GAIN_BOUNDS = (0.5, 1.5)
PRIOR_VARIANCE = 1e2


class VelocityResponse:
    """Per-axis RLS on v_{k+1} = a v_k + b c_{k-1} + w; tau = -Ts / ln a, g = b / (1 - a).

    ts_s: the sampling period (s); prior_tau_s: the lag used until the estimate holds (s);
    min_samples: the informative samples per axis before it may; period_tolerance: the share of Ts
    by which two samples may be further apart than Ts and still form one (a late tick is left out).
    """

    def __init__(self, ts_s: float, prior_tau_s: float, min_samples: int = 100, period_tolerance: float = 0.25):
        self.ts_s = ts_s
        self.prior_tau_s = prior_tau_s
        self.min_samples = min_samples
        self.period_tolerance = period_tolerance
        prior_a = math.exp(-ts_s / prior_tau_s) if prior_tau_s > 0 else 0.0
        self.theta = np.tile([prior_a, 1.0 - prior_a, 0.0], (2, 1))  # per axis: a, b, w
        self.p = np.tile(np.eye(3) * PRIOR_VARIANCE, (2, 1, 1))
        self.samples = np.zeros(2, dtype=int)
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None  # time us, velocity, command then
        self._before: np.ndarray | None = None  # the command of the tick before that

    def update(self, time_us: int, velocity_ne_m_s: np.ndarray, command_ne_m_s: np.ndarray) -> None:
        """A tick: the velocity measured now and the command sent now (held until the next tick)."""
        v = np.asarray(velocity_ne_m_s, dtype=float)
        if self._last is not None:
            t0, v0, c0 = self._last
            dt = (time_us - t0) * 1e-6
            c_used = self._before
            if c_used is not None and abs(dt - self.ts_s) <= self.period_tolerance * self.ts_s:
                for axis in range(2):
                    if abs(c_used[axis] - v0[axis]) >= INFORMATIVE_M_S:
                        self._fit(axis, np.array([v0[axis], c_used[axis], 1.0]), v[axis])
            self._before = c0
        self._last = (time_us, v, np.asarray(command_ne_m_s, dtype=float))

    def _fit(self, axis: int, phi: np.ndarray, y: float) -> None:
        p, theta = self.p[axis], self.theta[axis]
        k = p @ phi / (1.0 + phi @ p @ phi)
        self.theta[axis] = theta + k * (y - phi @ theta)
        self.p[axis] = p - np.outer(k, phi @ p)
        self.samples[axis] += 1

    def reset(self) -> None:
        """The next sample starts a new pair (the vehicle stopped flying its commands)."""
        self._last = None

    def axis(self, axis: int) -> tuple[float, float] | None:
        """(tau s, gain) of one axis once its estimate holds, else None."""
        a, b = self.theta[axis][:2]
        if self.samples[axis] < self.min_samples or not 0.0 < a < 1.0:
            return None
        tau, gain = -self.ts_s / math.log(a), b / (1.0 - a)
        if not (TAU_BOUNDS_S[0] <= tau <= TAU_BOUNDS_S[1] and GAIN_BOUNDS[0] <= gain <= GAIN_BOUNDS[1]):
            return None
        return tau, gain

    @property
    def ready(self) -> bool:
        return all(self.axis(i) is not None for i in range(2))

    def response(self) -> tuple[np.ndarray, np.ndarray]:
        """(tau s, gain) per axis (N, E): the estimate where it holds, the prior (gain 1) where not."""
        taus, gains = np.full(2, self.prior_tau_s), np.ones(2)
        for i in range(2):
            found = self.axis(i)
            if found is not None:
                taus[i], gains[i] = found
        return taus, gains
