"""The IMU's vibration metrics, as PX4's VehicleIMU keeps them for vehicle_imu_status and the VIBRATION message.

PX4 (src/modules/sensors/vehicle_imu/VehicleIMU.cpp, UpdateAccelVibrationMetrics and
UpdateGyroVibrationMetrics) filters, on every integrated IMU sample, with 0.99 * metric + 0.01 * value:
the accelerometer's high-frequency vibration, the length of (delta velocity - the previous delta velocity),
m/s; the gyro's, the length of (delta angle - the previous delta angle), rad; and the coning metric, the
length of (delta angle x the previous delta angle), rad^2. VIBRATION carries them as vibration_z, _y and _x
(src/modules/mavlink/streams/VIBRATION.hpp). Here a sample is one control tick's IMU sample, its deltas
the rates times the tick.
"""

from __future__ import annotations

import math

KEEP = 0.99  # PX4's filter: metric = KEEP * metric + (1 - KEEP) * value


class ImuStatus:
    """Vibration metrics of one IMU, updated with each sample."""

    def __init__(self) -> None:
        self.accel_vibration_m_s = 0.0
        self.gyro_vibration_rad = 0.0
        self.coning_rad2 = 0.0
        self._dv = (0.0, 0.0, 0.0)  # the previous sample's delta velocity, m/s
        self._da = (0.0, 0.0, 0.0)  # and delta angle, rad

    def update(self, accel_m_s2: tuple[float, float, float], gyro_rad_s: tuple[float, float, float], dt: float) -> None:
        vx, vy, vz = accel_m_s2[0] * dt, accel_m_s2[1] * dt, accel_m_s2[2] * dt
        ax, ay, az = gyro_rad_s[0] * dt, gyro_rad_s[1] * dt, gyro_rad_s[2] * dt
        pvx, pvy, pvz = self._dv
        pax, pay, paz = self._da
        new = 1.0 - KEEP
        self.accel_vibration_m_s = KEEP * self.accel_vibration_m_s + new * math.hypot(vx - pvx, vy - pvy, vz - pvz)
        self.gyro_vibration_rad = KEEP * self.gyro_vibration_rad + new * math.hypot(ax - pax, ay - pay, az - paz)
        coning = math.hypot(ay * paz - az * pay, az * pax - ax * paz, ax * pay - ay * pax)
        self.coning_rad2 = KEEP * self.coning_rad2 + new * coning
        self._dv, self._da = (vx, vy, vz), (ax, ay, az)
