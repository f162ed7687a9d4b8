"""Position and velocity from GPS, barometer and accelerometer.

A fixed-gain (steady-state Kalman) observer per NED axis with states position, velocity and
accelerometer bias, predicted with the rotated accelerometer at the IMU rate. GPS arrives
late (its time of validity is in the past): innovations are taken against the state stored
at that time and applied now, as PX4's EKF2 does with its delayed horizon.
"""

from __future__ import annotations

import math

import numpy as np

from mavfleet.autopilot.hal import BaroSample, GpsSample, pressure_altitude_m
from mavfleet.autopilot.jit import jit_inline
from mavfleet.autopilot.mathutil import GRAVITY, Quat, Vec3, rotate
from mavfleet.logs.geodesy import GeodeticPoint, LocalTangentPlane

ORIGIN_FIXES = 10  # GPS fixes averaged to set the local origin


GPS_GATE_SIGMAS = 5.0  # PX4's EKF2_GPS_P_GATE: a fix this many sigmas from the prediction is rejected
GPS_GATE_MIN_M = 5.0  # never a gate tighter than this (the prediction drifts between fixes)
HISTORY = 400  # predicted states kept for the delayed fusion (1.6 s at 250 Hz)
# the filter's state array: position (m), velocity (m/s), accelerometer bias (m/s^2), all NED; then the
# history's next slot and its length (whole numbers)
P, V, B, NEXT, LENGTH = slice(0, 3), slice(3, 6), slice(6, 9), 9, 10


class PositionEstimator:
    """NED position/velocity in a local frame whose origin is set from the first GPS fixes."""

    # continuous-time correction gains: (position, velocity, bias) per innovation kind. The GPS
    # velocity gains are high: the slow part of the position error comes from velocity errors the
    # accelerometer bias leaves, and GPS velocity is the cleaner measurement (3 cm/s white). With
    # (0, 1.5, 0.2) the two paper-mission vehicles' estimate errors differed by 0.030 m RMS (p95 of
    # seeds 1-10); with these, 0.024 m.
    GPS_POS_GAINS = (1.2, 0.6, 0.1)
    GPS_VEL_GAINS = (0.0, 3.0, 1.0)
    BARO_GAINS = (1.5, 0.8, 0.1)

    def __init__(self) -> None:
        self.state = np.zeros(11)  # see the slices above; p, v and b are views of it
        self.p, self.v, self.b = self.state[P], self.state[V], self.state[B]
        self.frame: LocalTangentPlane | None = None
        self.valid = False
        self.kinematic_acc: Vec3 = (0.0, 0.0, 0.0)  # low-passed GPS velocity derivative
        # the last HISTORY predicted states, one row each (time us, p, v), a ring: one array, not a tuple
        # per state, which lived in the garbage collector's youngest generation (a fleet worker's histories
        # made each of its passes traverse thousands of them)
        self.history = np.zeros((HISTORY, 7))
        self._pending: list[GpsSample] = []
        self._baro_ref_m: float | None = None
        self._baro_samples: list[float] = []
        self._last_gps: GpsSample | None = None
        self._last_gps_vel: Vec3 | None = None
        self.gps_rejected = 0  # fixes the innovation gate turned away
        self.gps_test_ratio = 0.0  # the last fix's horizontal innovation over the gate (> 1: rejected)

    def predict(self, time_us: int, q: Quat, accel: Vec3, dt: float) -> None:
        if self.valid:
            predict_into(self.state, self.history, time_us, q, accel, dt)

    def position_velocity(self) -> list[float]:
        """North, east, down (m) and their rates (m/s): the state now, as plain floats."""
        return self.state[0:6].tolist()

    def fuse_baro(self, baro: BaroSample, dt: float) -> None:
        alt = pressure_altitude_m(baro.pressure_pa)
        if not self.valid:
            self._baro_samples.append(alt)
            return
        z_meas = -(alt - self._baro_ref_m)
        self._correct(2, z_meas - self.p[2], self.BARO_GAINS, dt)

    def fuse_gps(self, gps: GpsSample, dt: float) -> bool:
        """Fuse a fix; False if it was rejected by the innovation gate (a GPS that jumped or stuck)."""
        if self.frame is None:
            self._update_kinematic_acc(gps)
            self._collect_origin(gps)
            return True
        n, e, _d = self.frame.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
        past = self._state_at(gps.time_us)
        gate = max(GPS_GATE_MIN_M, GPS_GATE_SIGMAS * gps.eph_m)
        self.gps_test_ratio = math.hypot(n - past[1], e - past[2]) / gate
        if self.gps_test_ratio > 1.0:
            self.gps_rejected += 1
            return False
        self._update_kinematic_acc(gps)
        for i, (meas, gains) in enumerate(((n, self.GPS_POS_GAINS), (e, self.GPS_POS_GAINS))):
            self._correct(i, meas - past[1 + i], gains, dt)
        for i in range(3):
            self._correct(i, gps.vel_ned_m_s[i] - past[4 + i], self.GPS_VEL_GAINS, dt)
        return True

    def reset_horizontal(self, gps: GpsSample) -> None:
        """Horizontal position and velocity from the fix (after a GPS loss, as EKF2's reset to GPS)."""
        if self.frame is None:
            return
        n, e, _d = self.frame.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
        self.p[0], self.p[1] = n, e
        self.v[0], self.v[1] = gps.vel_ned_m_s[0], gps.vel_ned_m_s[1]
        self.state[LENGTH] = 0

    def _correct(self, i: int, innovation: float, gains: tuple[float, float, float], dt: float) -> None:
        self.p[i] += gains[0] * innovation * dt
        self.v[i] += gains[1] * innovation * dt
        self.b[i] -= gains[2] * innovation * dt

    def _state_at(self, time_us: int) -> list[float]:
        """The newest stored state at or before time_us (time, p, v), else the oldest, else the state now."""
        h, length, next_slot = self.history, int(self.state[LENGTH]), int(self.state[NEXT])
        if not length:
            return [time_us, *self.position_velocity()]
        j = 0
        for back in range(1, length + 1):
            j = (next_slot - back) % HISTORY
            if h[j, 0] <= time_us:
                break
        return h[j].tolist()

    def _collect_origin(self, gps: GpsSample) -> None:
        self._pending.append(gps)
        if len(self._pending) < ORIGIN_FIXES or not self._baro_samples:
            return
        k = len(self._pending)
        lat = sum(g.lat_deg for g in self._pending) / k
        lon = sum(g.lon_deg for g in self._pending) / k
        alt = sum(g.alt_m for g in self._pending) / k
        self.frame = LocalTangentPlane(GeodeticPoint(lat, lon, alt))
        self._baro_ref_m = sum(self._baro_samples) / len(self._baro_samples)
        self.p[:] = 0.0
        self.v[:] = gps.vel_ned_m_s
        self._pending.clear()
        self._baro_samples.clear()
        self.valid = True

    def _update_kinematic_acc(self, gps: GpsSample) -> None:
        last = self._last_gps
        self._last_gps = gps
        if last is None:
            return
        dt = (gps.time_us - last.time_us) * 1e-6
        if dt <= 0:
            return
        a = 0.3  # low-pass weight per fix (about 0.3 s at 10 Hz)
        k = self.kinematic_acc
        self.kinematic_acc = tuple(
            (1 - a) * k[i] + a * (gps.vel_ned_m_s[i] - last.vel_ned_m_s[i]) / dt for i in range(3)
        )  # type: ignore[assignment]

    @property
    def origin(self) -> GeodeticPoint | None:
        return self.frame.origin if self.frame else None


@jit_inline
def predict_into(state, history, time_us, q, accel, dt):
    """Position (m) and velocity (m/s), NED, after dt (s) of the rotated specific force accel (m/s^2,
    body FRD) less the bias (NED), plus gravity: written into the state array (see its slices), and
    stored with time_us in the history's next row."""
    a = rotate(q, (accel[0], accel[1], accel[2]))
    out = [0.0] * 6
    for i in range(3):
        acc = a[i] - state[6 + i] + (GRAVITY if i == 2 else 0.0)
        out[i] = state[i] + (state[3 + i] + 0.5 * acc * dt) * dt
        out[3 + i] = state[3 + i] + acc * dt
    j = int(state[NEXT])
    history[j, 0] = time_us
    for i in range(6):
        state[i] = out[i]
        history[j, 1 + i] = out[i]
    state[NEXT] = (j + 1) % HISTORY
    state[LENGTH] = min(state[LENGTH] + 1.0, HISTORY)
