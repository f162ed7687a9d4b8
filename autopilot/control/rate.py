"""Body-rate PID: rate error to angular acceleration, then torque with the airframe's inertia.

As PX4's RateControl: D acts on the measured rate, low-passed (MC_DTERM_CUTOFF, first order; 0: off),
and the integrator does not grow in the direction the mixer could not give (anti-windup on the
allocation's saturation, one tick late as PX4 reads it back).
"""

from __future__ import annotations

import math

from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.params import ParameterStore


class RateController:
    """PID on body rates (FRD, rad/s), D on the measurement, clamped integrator."""

    def __init__(self, params: ParameterStore, inertia_kg_m2: Vec3) -> None:
        self.inertia = inertia_kg_m2
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates: Vec3 | None = None
        self._d = [0.0, 0.0, 0.0]  # the low-passed rate derivative, rad/s^2
        self._last_alpha = [0.0, 0.0, 0.0]
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        self.kp = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self.ki = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self.kd = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"])
        self.int_lim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])
        self.d_cutoff_hz = p["MC_DTERM_CUTOFF"]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates = None
        self._d = [0.0, 0.0, 0.0]
        self._last_alpha = [0.0, 0.0, 0.0]

    def update(
        self,
        rates_sp: Vec3,
        rates: Vec3,
        dt: float,
        freeze_integral: bool = False,
        saturated: tuple[bool, bool, bool] = (False, False, False),
    ) -> Vec3:
        """Body torque (N m, FRD) that drives the rates to the setpoint; `saturated`: the mixer's last cut."""
        prev = self._prev_rates or rates
        self._prev_rates = rates
        kp, ki, kd, lim, integ = self.kp, self.ki, self.kd, self.int_lim, self.integral
        fc = self.d_cutoff_hz
        a = 1.0 if fc <= 0 or dt <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            err = rates_sp[i] - rates[i]
            # no growth toward the torque the mixer already could not give
            wound = saturated[i] and err * self._last_alpha[i] > 0
            if not freeze_integral and not wound:
                v = integ[i] + ki[i] * err * dt
                integ[i] = -lim[i] if v < -lim[i] else lim[i] if v > lim[i] else v
            raw = (rates[i] - prev[i]) / dt if dt > 0 else 0.0
            self._d[i] += a * (raw - self._d[i])
            alpha[i] = kp[i] * err + integ[i] - kd[i] * self._d[i]
        self._last_alpha = alpha
        jx, jy, jz = self.inertia
        p, q, r = rates
        # tau = J*alpha + w x (J w)
        return (
            jx * alpha[0] + (jz - jy) * q * r,
            jy * alpha[1] + (jx - jz) * p * r,
            jz * alpha[2] + (jy - jx) * p * q,
        )
