"""Body-rate PID: rate error to a normalised torque, in PX4's units (1: the allocation's full range).

As PX4's RateControl (src/lib/rate_control/rate_control.cpp): K multiplies P, I and D; D acts on the
measured rate, low-passed (MC_DTERM_CUTOFF, first order; 0: off), feed-forward on the setpoint,
and the integrator does not grow in the direction the mixer could not give (anti-windup on the
allocation's saturation, one tick late as PX4 reads it back).
"""

from __future__ import annotations

import math

from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.params import ParameterStore


class RateController:
    """PID on body rates (FRD, rad/s), D on the measurement, clamped integrator."""

    def __init__(self, params: ParameterStore) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates: Vec3 | None = None
        self._d = [0.0, 0.0, 0.0]  # the low-passed rate derivative, rad/s^2
        self._last_torque = [0.0, 0.0, 0.0]
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        axes = ("ROLL", "PITCH", "YAW")
        k = [p[f"MC_{a}RATE_K"] for a in axes]
        self.kp = tuple(k[i] * p[f"MC_{a}RATE_P"] for i, a in enumerate(axes))
        self.ki = tuple(k[i] * p[f"MC_{a}RATE_I"] for i, a in enumerate(axes))
        self.kd = tuple(k[i] * p[f"MC_{a}RATE_D"] for i, a in enumerate(axes))
        self.kff = tuple(p[f"MC_{a}RATE_FF"] for a in axes)
        self.int_lim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])
        self.d_cutoff_hz = p["MC_DTERM_CUTOFF"]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates = None
        self._d = [0.0, 0.0, 0.0]
        self._last_torque = [0.0, 0.0, 0.0]

    def update(
        self,
        rates_sp: Vec3,
        rates: Vec3,
        dt: float,
        freeze_integral: bool = False,
        saturated: tuple[bool, bool, bool] = (False, False, False),
    ) -> Vec3:
        """Normalised body torque (FRD) that drives the rates to the setpoint; `saturated`: the mixer's last cut."""
        prev = self._prev_rates or rates
        self._prev_rates = rates
        kp, ki, kd, kff, lim, integ = self.kp, self.ki, self.kd, self.kff, self.int_lim, self.integral
        fc = self.d_cutoff_hz
        a = 1.0 if fc <= 0 or dt <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        torque = [0.0, 0.0, 0.0]
        for i in range(3):
            err = rates_sp[i] - rates[i]
            # no growth toward the torque the mixer already could not give
            wound = saturated[i] and err * self._last_torque[i] > 0
            if not freeze_integral and not wound:
                v = integ[i] + ki[i] * err * dt
                integ[i] = -lim[i] if v < -lim[i] else lim[i] if v > lim[i] else v
            raw = (rates[i] - prev[i]) / dt if dt > 0 else 0.0
            self._d[i] += a * (raw - self._d[i])
            torque[i] = kp[i] * err + integ[i] - kd[i] * self._d[i] + kff[i] * rates_sp[i]
        self._last_torque = torque
        return (torque[0], torque[1], torque[2])
