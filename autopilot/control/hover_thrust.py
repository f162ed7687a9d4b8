"""Hover thrust estimation: the collective thrust that holds the vehicle's weight, learnt in flight.

PX4's mc_hover_thrust_estimator (src/modules/mc_hover_thrust_estimator/zero_order_hover_thrust_ekf.cpp):
a one-state Kalman filter on the hover thrust h, with the measurement model
    a_up = g * T_up / h - g
(T_up: the vertical part of the normalised collective thrust, a_up: the measured upward
acceleration), an innovation gate (HTE_ACC_GATE), a measurement noise learnt from the
residuals, and a variance bump when the innovations stay biased (a payload dropped or added).
It fuses only in the air and below HTE_VXY_THR / HTE_VZ_THR (PX4 instead inflates the noise
above them). The estimate is kept within MPC_THR_HOVER +- HTE_THR_RANGE.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.params import ParameterStore

GRAVITY = 9.80665
ACC_VAR_INIT = 5.0  # (m/s^2)^2, PX4's initial measurement noise
ACC_VAR_MIN, ACC_VAR_MAX = 1.0, 400.0
LPF_TIME_CONSTANT_S = 1.0
NOISE_LEARNING_TIME_CONSTANT_S = 2.0
LARGE_OFFSET_RATIO = 0.2


class HoverThrustEstimator:
    """Hover thrust (normalised collective, 0..1) from thrust and vertical acceleration."""

    def __init__(self, params: ParameterStore) -> None:
        self.apply_params(params)
        self.reset()

    def apply_params(self, p: ParameterStore) -> None:
        self.nominal = p["MPC_THR_HOVER"]
        self.enabled = bool(p["MPC_USE_HTE"])
        self._process_var = p["HTE_HT_NOISE"] ** 2
        self._gate = p["HTE_ACC_GATE"]
        self._init_var = p["HTE_HT_ERR_INIT"] ** 2
        self._vxy_max, self._vz_max = p["HTE_VXY_THR"], p["HTE_VZ_THR"]
        self._range = p["HTE_THR_RANGE"]

    def reset(self) -> None:
        self.estimate = self.nominal
        self.variance = self._init_var
        self._acc_var = ACC_VAR_INIT
        self._residual_lpf = 0.0
        self._ratio_lpf = 0.0

    @property
    def hover_thrust(self) -> float:
        """What the position loop uses: the estimate, or MPC_THR_HOVER with MPC_USE_HTE = 0."""
        return self.estimate if self.enabled else self.nominal

    def update(self, thrust_up: float, acc_up_m_s2: float, vel_ned_m_s: tuple[float, float, float], dt: float) -> None:
        """One step in the air: thrust_up (normalised, vertical part), acc_up (m/s^2, measured, up positive)."""
        self.variance += self._process_var * dt * dt
        if thrust_up <= 0.0 or math.hypot(vel_ned_m_s[0], vel_ned_m_s[1]) > self._vxy_max:
            return
        if abs(vel_ned_m_s[2]) > self._vz_max:
            return
        h = self.estimate
        jac = -GRAVITY * thrust_up / (h * h)
        innov_var = max(jac * self.variance * jac + self._acc_var, self._acc_var)
        innov = acc_up_m_s2 - (GRAVITY * thrust_up / h - GRAVITY)
        gain = self.variance * jac / innov_var
        ratio = innov * innov / (self._gate * self._gate * innov_var)
        residual = innov
        if ratio < 1.0:
            lo, hi = max(0.1, self.nominal - self._range), min(0.9, self.nominal + self._range)
            self.estimate = min(hi, max(lo, h + gain * innov))
            self.variance = min(1.0, max(1e-10, (1.0 - gain * jac) * self.variance))
            residual = acc_up_m_s2 - (GRAVITY * thrust_up / self.estimate - GRAVITY)
        elif abs(self._ratio_lpf) > LARGE_OFFSET_RATIO:  # biased for a while: the hover thrust really changed
            self.variance += 1e3 * self._process_var * dt
        a = dt / (LPF_TIME_CONSTANT_S + dt)
        self._residual_lpf += a * (residual - self._residual_lpf)
        self._ratio_lpf += a * (math.copysign(min(1.0, ratio), innov) - self._ratio_lpf)
        b = dt / (NOISE_LEARNING_TIME_CONSTANT_S + dt)
        unbiased = residual - self._residual_lpf
        acc_var = (1.0 - b) * self._acc_var + b * (unbiased * unbiased + jac * self.variance * jac)
        self._acc_var = min(ACC_VAR_MAX, max(ACC_VAR_MIN, acc_var))
