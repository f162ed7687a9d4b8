"""Body-rate PID: rate error to a normalised torque, in PX4's units (1: the allocation's full range).

As PX4's RateControl (src/lib/rate_control/rate_control.cpp): K multiplies P, I and D; D acts on the
measured rate, low-passed (MC_DTERM_CUTOFF, first order; 0: off), feed-forward on the setpoint,
and the integrator does not grow in the direction the mixer could not give (anti-windup on the
allocation's saturation, one tick late as PX4 reads it back). The law is `rate_torque`, compiled
(mavfleet.autopilot.jit): it runs every control tick.
"""

from __future__ import annotations

import math

import numpy as np

from mavfleet.autopilot.jit import jit_inline
from mavfleet.autopilot.mathutil import Vec3
from mavfleet.autopilot.params import ParameterStore

# the controller's state, one float64 array: integral, previous rates, filtered derivative, last torque
INTEGRAL, PREV, D, LAST, HAS_PREV = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), 12


class RateController:
    """PID on body rates (FRD, rad/s), D on the measurement, clamped integrator."""

    def __init__(self, params: ParameterStore) -> None:
        self.state = np.zeros(13)
        self.integral = self.state[INTEGRAL]  # normalised torque, a view of the state
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        axes = ("ROLL", "PITCH", "YAW")
        k = [p[f"MC_{a}RATE_K"] for a in axes]
        self.kp = tuple(float(k[i] * p[f"MC_{a}RATE_P"]) for i, a in enumerate(axes))
        self.ki = tuple(float(k[i] * p[f"MC_{a}RATE_I"]) for i, a in enumerate(axes))
        self.kd = tuple(float(k[i] * p[f"MC_{a}RATE_D"]) for i, a in enumerate(axes))
        self.kff = tuple(float(p[f"MC_{a}RATE_FF"]) for a in axes)
        self.int_lim = tuple(float(p[n]) for n in ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"))
        self.d_cutoff_hz = float(p["MC_DTERM_CUTOFF"])
        self._gains = np.array([*self.kp, *self.ki, *self.kd, *self.kff, *self.int_lim, self.d_cutoff_hz])

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(
        self,
        rates_sp: Vec3,
        rates: Vec3,
        dt: float,
        freeze_integral: bool = False,
        saturated: tuple[bool, bool, bool] = (False, False, False),
    ) -> Vec3:
        """Normalised body torque (FRD) that drives the rates to the setpoint; `saturated`: the mixer's last cut."""
        return rate_torque(self.state, self._gains, rates_sp, rates, dt, freeze_integral, saturated)


@jit_inline
def rate_torque(state, gains, rates_sp, rates, dt, freeze_integral, saturated):
    """One step of the rate PID. state: the controller's array (see the slices above); gains: kp, ki, kd,
    kff, integrator limits (3 each) and the D cutoff (Hz); rates_sp, rates: rad/s FRD; dt: s.
    Returns the normalised torque (FRD)."""
    if state[HAS_PREV] == 0.0:
        state[3], state[4], state[5] = rates[0], rates[1], rates[2]
        state[HAS_PREV] = 1.0
    fc = gains[15]
    a = 1.0 if fc <= 0 or dt <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * dt)
    torque = [0.0, 0.0, 0.0]
    for i in range(3):
        err = rates_sp[i] - rates[i]
        # no growth toward the torque the mixer already could not give
        wound = saturated[i] and err * state[9 + i] > 0
        if not freeze_integral and not wound:
            lim = gains[12 + i]
            v = state[i] + gains[3 + i] * err * dt
            state[i] = -lim if v < -lim else lim if v > lim else v
        raw = (rates[i] - state[3 + i]) / dt if dt > 0 else 0.0
        state[3 + i] = rates[i]
        state[6 + i] += a * (raw - state[6 + i])
        torque[i] = gains[i] * err + state[i] - gains[6 + i] * state[6 + i] + gains[9 + i] * rates_sp[i]
        state[9 + i] = torque[i]
    return (torque[0], torque[1], torque[2])
