"""Attitude from gyro, accelerometer and magnetometer: a Mahony complementary filter.

At boot the vehicle rests: the first second of samples gives the gyro bias (their mean)
and the initial attitude (gravity and magnetic field). In flight the gyro carries the
attitude and weak corrections remove drift: the accelerometer's gravity direction is
corrected for the vehicle's own acceleration (from GPS velocity), as PX4's
attitude_estimator_q does, and its gain is low so manoeuvres do not tilt the estimate.
"""

from __future__ import annotations

import math

import numpy as np

from mavfleet.autopilot.jit import jit_inline, jittable
from mavfleet.autopilot.mathutil import (
    GRAVITY,
    Quat,
    Vec3,
    cross,
    norm3,
    quat_from_euler,
    quat_mul,
    quat_normalize,
    rotate,
    rotate_inv,
)

GRAVITY_CORRECTION_PERIOD_S = 0.02  # the gravity correction is slow (20 s); 50 Hz is plenty
NO_MAG = (0.0, 0.0, 0.0)
# the filter's state array: gyro bias (rad/s), time since the last gravity correction (s), low-passed
# tilt error (rad), time converged (s), the IMU period (s)
BIAS, SINCE_GRAVITY, TILT_LP, CONVERGED, IMU_DT = slice(0, 3), 3, 4, 5, 6


class AttitudeEstimator:
    """Quaternion attitude and gyro bias; call update() at the IMU rate."""

    def __init__(
        self,
        kp_acc: float = 0.05,
        kp_mag: float = 0.1,
        ki: float = 0.002,
        declination_rad: float = 0.0,
        init_samples: int = 250,
    ) -> None:
        """The gains (kp_acc, kp_mag: 1/s, ki: 1/s^2) and the declination (rad) stay as built."""
        self.kp_acc = kp_acc
        self.kp_mag = kp_mag
        self.ki = ki
        self.declination_rad = declination_rad
        self.q: Quat = (1.0, 0.0, 0.0, 0.0)
        self.rates: Vec3 = (0.0, 0.0, 0.0)
        self.initialized = False
        self.state = np.zeros(7)  # gyro bias, time since gravity correction, tilt error lp, converged, imu dt
        self.state[IMU_DT] = 0.004
        self.kinematic_acc_ned: Vec3 = (0.0, 0.0, 0.0)
        self._init_samples = init_samples
        self._sums = [0.0] * 9  # gyro, accel, mag
        self._count = 0
        self._mag_count = 0

    def set_kinematic_acceleration(self, acc_ned: Vec3) -> None:
        """The vehicle's own acceleration (NED, m/s^2), removed from the accelerometer's gravity."""
        self.kinematic_acc_ned = (float(acc_ned[0]), float(acc_ned[1]), float(acc_ned[2]))

    def correct_tilt(self, delta_ned_rad: Vec3) -> None:
        """Rotate the estimate by a small rotation vector given in NED (rad)."""
        dx, dy, dz = delta_ned_rad
        self.q = quat_normalize(quat_mul((1.0, 0.5 * dx, 0.5 * dy, 0.5 * dz), self.q))

    def update(self, gyro: Vec3, accel: Vec3, mag: Vec3 | None, dt: float) -> None:
        if not self.initialized:
            self._accumulate(gyro, accel, mag)
            return
        self.q, self.rates = mahony_step(self.state, self.q, gyro, accel, mag if mag is not None else NO_MAG,
                                         mag is not None, dt, self.kinematic_acc_ned, self.kp_acc, self.kp_mag,
                                         self.ki, self.declination_rad)  # fmt: skip

    @property
    def gyro_bias(self) -> list[float]:
        """Estimated gyro bias (rad/s, FRD)."""
        return self.state[BIAS].tolist()

    @property
    def converged_s(self) -> float:
        """Time (s) since the low-passed tilt error went below 0.02 rad."""
        return float(self.state[CONVERGED])

    @property
    def tilt_error_lp(self) -> float:
        return float(self.state[TILT_LP])

    def _accumulate(self, gyro: Vec3, accel: Vec3, mag: Vec3 | None) -> None:
        s = self._sums
        for i in range(3):
            s[i] += gyro[i]
            s[3 + i] += accel[i]
        self._count += 1
        if mag is not None:
            for i in range(3):
                s[6 + i] += mag[i]
            self._mag_count += 1
        if self._count >= self._init_samples and self._mag_count:
            n, nm = self._count, self._mag_count
            self.state[BIAS] = [s[i] / n for i in range(3)]
            self._initialize((s[3] / n, s[4] / n, s[5] / n), (s[6] / nm, s[7] / nm, s[8] / nm))

    def _initialize(self, accel: Vec3, mag: Vec3) -> None:
        ax, ay, az = accel
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        q0 = quat_from_euler(roll, pitch, 0.0)
        m = rotate(q0, mag)
        yaw = self.declination_rad - math.atan2(m[1], m[0])
        self.q = quat_from_euler(roll, pitch, yaw)
        self.initialized = True


@jit_inline
def mahony_step(state, q, gyro, accel, mag, has_mag, dt, kin_acc_ned, kp_acc, kp_mag, ki, declination_rad):
    """One IMU step of the filter (state: the array above, updated): the attitude q (body FRD to NED)
    and the bias-corrected rates (rad/s, FRD). gyro (rad/s), accel (specific force, m/s^2), mag (gauss)
    in body FRD; kin_acc_ned: the vehicle's own acceleration (m/s^2, NED)."""
    ex = ey = ez = 0.0
    state[SINCE_GRAVITY] += dt
    if state[SINCE_GRAVITY] >= GRAVITY_CORRECTION_PERIOD_S:
        ex, ey, ez = _gravity_correction(state, q, accel, kin_acc_ned, kp_acc, state[SINCE_GRAVITY])
        state[SINCE_GRAVITY] = 0.0
    if has_mag:
        m = rotate(q, mag)
        yaw_err = math.atan2(m[1], m[0]) - declination_rad
        yaw_err = (yaw_err + math.pi) % (2 * math.pi) - math.pi
        cb = rotate_inv(q, (0.0, 0.0, -kp_mag * yaw_err))  # turn the estimate back by the error
        ex, ey, ez = ex + cb[0], ey + cb[1], ez + cb[2]
    state[IMU_DT] = dt
    k = ki * dt
    state[0] -= k * ex
    state[1] -= k * ey
    state[2] -= k * ez
    wx, wy, wz = gyro[0] - state[0], gyro[1] - state[1], gyro[2] - state[2]
    rates = (wx, wy, wz)
    wx, wy, wz = wx + ex, wy + ey, wz + ez
    w, x, y, z = q
    h = 0.5 * dt
    w, x, y, z = (
        w + h * (-x * wx - y * wy - z * wz),
        x + h * (w * wx + y * wz - z * wy),
        y + h * (w * wy - x * wz + z * wx),
        z + h * (w * wz + x * wy - y * wx),
    )
    s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    state[CONVERGED] = state[CONVERGED] + dt if state[TILT_LP] < 0.02 else 0.0
    return (w * s, x * s, y * s, z * s), rates


@jittable
def _gravity_correction(state, q, accel, kin_acc_ned, kp_acc, period_s):
    """Rate correction (rad/s, body) that turns the estimated down toward the measured one.

    Scaled to be applied during one IMU step for a whole correction period.
    """
    ka = rotate_inv(q, kin_acc_ned)
    up = (accel[0] - ka[0], accel[1] - ka[1], accel[2] - ka[2])
    n = norm3(up)
    if not 0.5 * GRAVITY < n < 1.5 * GRAVITY:
        return (0.0, 0.0, 0.0)
    down_meas = (-up[0] / n, -up[1] / n, -up[2] / n)
    c = cross(down_meas, rotate_inv(q, (0.0, 0.0, 1.0)))
    state[TILT_LP] += (norm3(c) - state[TILT_LP]) * min(1.0, period_s / 0.5)
    k = kp_acc * period_s / state[IMU_DT]
    return (k * c[0], k * c[1], k * c[2])
