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

import numpy as np

from mavfleet.autopilot.jit import direct, jit
from mavfleet.autopilot.mathutil import GRAVITY, hypot
from mavfleet.autopilot.params import ParameterStore

ACC_VAR_INIT = 5.0  # (m/s^2)^2, PX4's initial measurement noise
ACC_VAR_MIN, ACC_VAR_MAX = 1.0, 400.0
LPF_TIME_CONSTANT_S = 1.0
NOISE_LEARNING_TIME_CONSTANT_S = 2.0
LARGE_OFFSET_RATIO = 0.2

# the filter's state, indices into HoverThrustEstimator._state
ESTIMATE, VARIANCE, ACC_VAR, RESIDUAL_LPF, RATIO_LPF = range(5)
STATE_SIZE = 5


class HoverThrustEstimator:
    """Hover thrust (normalised collective, 0..1) from thrust and vertical acceleration; the filter's step is the
    compiled law `hover_thrust_step`, on the filter's state kept in one array."""

    def __init__(self, params: ParameterStore) -> None:
        self._state = np.zeros(STATE_SIZE)
        self.apply_params(params)
        self.reset()

    def apply_params(self, p: ParameterStore) -> None:
        self.nominal = p["MPC_THR_HOVER"]
        self.enabled = bool(p["MPC_USE_HTE"])
        self._init_var = p["HTE_HT_ERR_INIT"] ** 2
        # hover_thrust_step's arguments that only parameters change
        self._constants = (self.nominal, p["HTE_HT_NOISE"] ** 2, p["HTE_ACC_GATE"], p["HTE_VXY_THR"], p["HTE_VZ_THR"],
                           p["HTE_THR_RANGE"])  # fmt: skip

    def reset(self) -> None:
        self._state[:] = (self.nominal, self._init_var, ACC_VAR_INIT, 0.0, 0.0)

    @property
    def estimate(self) -> float:
        """The hover thrust estimate (normalised collective thrust, 0..1)."""
        return float(self._state[ESTIMATE])

    @property
    def variance(self) -> float:
        return float(self._state[VARIANCE])

    @property
    def hover_thrust(self) -> float:
        """What the position loop uses: the estimate, or MPC_THR_HOVER with MPC_USE_HTE = 0."""
        return float(self._state[ESTIMATE]) if self.enabled else self.nominal

    def update(self, thrust_up: float, acc_up_m_s2: float, vel_ned_m_s: tuple[float, float, float], dt: float) -> None:
        """One step in the air: thrust_up (normalised, vertical part), acc_up (m/s^2, measured, up positive)."""
        _hover_thrust_step(self._state, thrust_up, acc_up_m_s2, vel_ned_m_s, dt, *self._constants)


@jit
def hover_thrust_step(state, thrust_up, acc_up_m_s2, vel_ned_m_s, dt, nominal, process_var, gate, vxy_max, vz_max,
                      thr_range):  # fmt: skip
    """One step of the filter in the air, on `state` (ESTIMATE ... RATIO_LPF) in place: thrust_up (normalised,
    vertical part), acc_up (m/s^2, measured, up positive), the velocity (NED m/s), dt (s); then the parameters
    (MPC_THR_HOVER, HTE_HT_NOISE squared, HTE_ACC_GATE, HTE_VXY_THR, HTE_VZ_THR, HTE_THR_RANGE)."""
    state[VARIANCE] += process_var * dt * dt
    if thrust_up <= 0.0 or hypot(vel_ned_m_s[0], vel_ned_m_s[1]) > vxy_max:
        return
    if abs(vel_ned_m_s[2]) > vz_max:
        return
    h = state[ESTIMATE]
    jac = -GRAVITY * thrust_up / (h * h)
    innov_var = max(jac * state[VARIANCE] * jac + state[ACC_VAR], state[ACC_VAR])
    innov = acc_up_m_s2 - (GRAVITY * thrust_up / h - GRAVITY)
    gain = state[VARIANCE] * jac / innov_var
    ratio = innov * innov / (gate * gate * innov_var)
    residual = innov
    if ratio < 1.0:
        lo, hi = max(0.1, nominal - thr_range), min(0.9, nominal + thr_range)
        state[ESTIMATE] = min(hi, max(lo, h + gain * innov))
        state[VARIANCE] = min(1.0, max(1e-10, (1.0 - gain * jac) * state[VARIANCE]))
        residual = acc_up_m_s2 - (GRAVITY * thrust_up / state[ESTIMATE] - GRAVITY)
    elif abs(state[RATIO_LPF]) > LARGE_OFFSET_RATIO:  # biased for a while: the hover thrust really changed
        state[VARIANCE] += 1e3 * process_var * dt
    a = dt / (LPF_TIME_CONSTANT_S + dt)
    state[RESIDUAL_LPF] += a * (residual - state[RESIDUAL_LPF])
    state[RATIO_LPF] += a * (math.copysign(min(1.0, ratio), innov) - state[RATIO_LPF])
    b = dt / (NOISE_LEARNING_TIME_CONSTANT_S + dt)
    unbiased = residual - state[RESIDUAL_LPF]
    acc_var = (1.0 - b) * state[ACC_VAR] + b * (unbiased * unbiased + jac * state[VARIANCE] * jac)
    state[ACC_VAR] = min(ACC_VAR_MAX, max(ACC_VAR_MIN, acc_var))


_hover_thrust_step = direct(hover_thrust_step)


def compile_for_flight() -> None:
    """Compile hover_thrust_step for the argument types Autopilot passes in flight (control.outer_loop)."""
    HoverThrustEstimator(ParameterStore()).update(0.5, 0.0, (0.0, 0.0, 0.0), 0.02)
