"""The estimator as the controllers see it: sensor frames in, Estimate out."""

from __future__ import annotations

import math

from mavfleet.autopilot.estimator.attitude import NO_MAG, AttitudeEstimator, mahony_step
from mavfleet.autopilot.estimator.estimate import Estimate
from mavfleet.autopilot.estimator.position import PositionEstimator, predict_into
from mavfleet.autopilot.hal import SensorFrame
from mavfleet.autopilot.jit import direct, jit
from mavfleet.autopilot.mathutil import GRAVITY
from mavfleet.logs.geodesy import GeodeticPoint

ATTITUDE_SETTLE_S = 0.5
# rate (1/s) at which a horizontal accelerometer bias seen by the position filter is
# handed to the attitude filter as tilt error (the two are indistinguishable in hover)
TILT_FROM_BIAS_GAIN = 0.5
GPS_TIMEOUT_US = 5_000_000  # PX4's EKF2_NOAID_TOUT: dead reckoning this long, then the position is invalid


class Estimator:
    """Attitude and position estimators run in order on every IMU sample."""

    name = "ekf"

    def __init__(self, declination_rad: float = 0.0) -> None:
        self.attitude = AttitudeEstimator(declination_rad=declination_rad)
        self.position = PositionEstimator()
        self._last_imu_us: int | None = None
        self._last_baro_us: int | None = None
        self._last_gps_us: int | None = None
        self._gps_lost_after_us = math.inf  # the last fused fix's time + GPS_TIMEOUT_US; none fused: never
        a, p = self.attitude, self.position
        self._imu_step_constants = (a.state, a.kp_acc, a.kp_mag, a.ki, a.declination_rad, p.state, p.history)

    @property
    def gps_lost(self) -> bool:
        """No GPS fix fused (none came, or the gate rejected them) for GPS_TIMEOUT_US."""
        return self._last_imu_us is not None and self._last_imu_us > self._gps_lost_after_us

    def update(self, frame: SensorFrame) -> Estimate:
        imu = frame.imu
        dt = 0.0 if self._last_imu_us is None else (imu.time_us - self._last_imu_us) * 1e-6
        self._last_imu_us = imu.time_us
        att, pos = self.attitude, self.position
        if dt > 0:
            mag = frame.mag.field_gauss if frame.mag else None
            filtering = att.initialized  # else the sample goes to the filter's initial average, as its update does
            if not filtering:
                att.update(imu.gyro_rad_s, imu.accel_m_s2, mag, dt)
            if filtering or pos.valid:  # both steps, or the one that runs, in one compiled call
                att.q, att.rates = _imu_step(att.q, att.rates, imu.gyro_rad_s, imu.accel_m_s2, mag or NO_MAG,
                                            mag is not None, dt, att.kinematic_acc_ned, imu.time_us, filtering,
                                            pos.valid, *self._imu_step_constants)  # fmt: skip
        elif frame.mag is not None:
            att.update(imu.gyro_rad_s, imu.accel_m_s2, frame.mag.field_gauss, 0.0)
        if frame.baro is not None:
            pos.fuse_baro(frame.baro, _interval_s(self._last_baro_us, frame.baro.time_us, 0.02))
            self._last_baro_us = frame.baro.time_us
        if frame.gps is not None:
            gps_dt = _interval_s(self._last_gps_us, frame.gps.time_us, 0.1)
            if self.gps_lost:  # back after a loss: take the fix as it is (EKF2 resets to GPS), then fuse on
                pos.reset_horizontal(frame.gps)
            fused = pos.fuse_gps(frame.gps, gps_dt)
            self._last_gps_us = frame.gps.time_us
            if fused:
                self._gps_lost_after_us = frame.gps.time_us + GPS_TIMEOUT_US
            if pos.valid and fused:  # the bias only changes when GPS or baro correct it
                self._tilt_from_bias(gps_dt)
            # the filter's own acceleration changes with the GPS velocity only: the attitude filter takes it
            # from its next step on
            att.set_kinematic_acceleration(pos.kinematic_acc)
        pv = pos.position_velocity()
        return Estimate(
            imu.time_us,
            (pv[0], pv[1], pv[2]),
            (pv[3], pv[4], pv[5]),
            att.q,
            att.rates,
            att.initialized and att.converged_s >= ATTITUDE_SETTLE_S,
            pos.valid and imu.time_us <= self._gps_lost_after_us,  # not gps_lost, at this sample
        )

    def _tilt_from_bias(self, dt: float) -> None:
        """A horizontal NED acceleration error (g*dy, -g*dx) comes from a tilt error (dx, dy)."""
        b = self.position.b
        k = TILT_FROM_BIAS_GAIN * dt
        self.attitude.correct_tilt((-b[1] / GRAVITY * k, b[0] / GRAVITY * k, 0.0))
        b[0] -= k * b[0]
        b[1] -= k * b[1]

    @property
    def origin(self) -> GeodeticPoint | None:
        return self.position.origin


def _interval_s(last_us: int | None, now_us: int, default_s: float) -> float:
    """Time since the previous sample of a sensor (s), capped so a gap cannot over-correct."""
    if last_us is None or now_us <= last_us:
        return default_s
    return min((now_us - last_us) * 1e-6, 0.5)


@jit
def imu_step(q, rates, gyro, accel, mag, has_mag, dt, kin_acc_ned, time_us, filtering, predicting, att_state, kp_acc,
             kp_mag, ki, declination_rad, pos_state, history):  # fmt: skip
    """The attitude filter's step (mahony_step) if `filtering`, then the position prediction with the attitude
    (predict_into) if `predicting`, as AttitudeEstimator.update and PositionEstimator.predict run them: the
    attitude (body FRD to NED) and the bias-corrected rates (rad/s, FRD), q and rates as given if not filtering.
    After the flags come the two filters' arrays and the attitude filter's gains, which stay as they were built.
    One compiled function for every IMU sample of a flight, so a cold start compiles the two steps once."""
    if filtering:
        q, rates = mahony_step(att_state, q, gyro, accel, mag, has_mag, dt, kin_acc_ned, kp_acc, kp_mag, ki,
                               declination_rad)  # fmt: skip
    if predicting:
        predict_into(pos_state, history, time_us, q, accel, dt)
    return q, rates


_imu_step = direct(imu_step)  # every IMU sample: past numba's dispatcher


def compile_for_flight() -> None:
    """Compile imu_step for the argument types Estimator.update passes in flight (the autopilot's
    compile_for_flight), on a throwaway estimator's state."""
    e = Estimator()
    a = e.attitude
    _imu_step(a.q, a.rates, (0.0, 0.0, 0.0), (0.0, 0.0, -GRAVITY), NO_MAG, False, 0.004, a.kinematic_acc_ned, 4000,
              True, True, *e._imu_step_constants)  # fmt: skip
