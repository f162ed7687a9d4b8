"""Body-rate PID: rate error to angular acceleration, then torque with the airframe's inertia."""

from __future__ import annotations

from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.params import ParameterStore


class RateController:
    """PID on body rates (FRD, rad/s), D on the measurement, clamped integrator."""

    def __init__(self, params: ParameterStore, inertia_kg_m2: Vec3) -> None:
        self.inertia = inertia_kg_m2
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates: Vec3 | None = None
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        self.kp = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self.ki = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self.kd = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"])
        self.int_lim = (p["MC_RR_INT_LIM"], p["MC_PR_INT_LIM"], p["MC_YR_INT_LIM"])

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_rates = None

    def update(self, rates_sp: Vec3, rates: Vec3, dt: float, freeze_integral: bool = False) -> Vec3:
        """Body torque (N m, FRD) that drives the rates to the setpoint."""
        prev = self._prev_rates or rates
        self._prev_rates = rates
        kp, ki, kd, lim, integ = self.kp, self.ki, self.kd, self.int_lim, self.integral
        alpha = [0.0, 0.0, 0.0]
        for i in range(3):
            err = rates_sp[i] - rates[i]
            if not freeze_integral:
                v = integ[i] + ki[i] * err * dt
                integ[i] = -lim[i] if v < -lim[i] else lim[i] if v > lim[i] else v
            d = (rates[i] - prev[i]) / dt if dt > 0 else 0.0
            alpha[i] = kp[i] * err + integ[i] - kd[i] * d
        jx, jy, jz = self.inertia
        p, q, r = rates
        # tau = J*alpha + w x (J w)
        return (
            jx * alpha[0] + (jz - jy) * q * r,
            jy * alpha[1] + (jx - jz) * p * r,
            jz * alpha[2] + (jy - jx) * p * q,
        )
