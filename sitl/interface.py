"""The narrow interface between the simulated vehicle and its flight software.

Sensor samples go out of sitl/, rotor commands come in. Vectors are plain tuples of floats
(cheap to build at the control rate; the records are not frozen for the same reason:
treat them as read-only); frames are body FRD for inertial sensors and NED for
GPS velocity. Times are simulation microseconds since boot.
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(slots=True)  # built every tick: not frozen, which costs 3x to construct
class ImuSample:
    time_us: int
    gyro_rad_s: Vec3  # body FRD angular rate
    accel_m_s2: Vec3  # body FRD specific force (reads -g on z at rest)


@dataclass(slots=True)
class BaroSample:
    time_us: int
    pressure_pa: float
    temperature_c: float


@dataclass(slots=True)
class MagSample:
    time_us: int
    field_gauss: Vec3  # body FRD


@dataclass(slots=True)
class GpsSample:
    time_us: int  # time of validity (the receiver's measurement time), not of delivery
    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level
    vel_ned_m_s: Vec3
    eph_m: float  # horizontal position accuracy (1 sigma)
    epv_m: float
    fix_type: int  # 3 = 3D fix, as MAVLink GPS_FIX_TYPE
    satellites: int


@dataclass(slots=True)
class BatterySample:
    time_us: int
    voltage_v: float
    current_a: float
    remaining: float  # state of charge, 0..1
    consumed_mah: float
    cells: int


@dataclass(slots=True)
class SensorFrame:
    """What the flight software receives at one control tick; a sensor without a new sample is None."""

    imu: ImuSample
    baro: BaroSample | None
    mag: MagSample | None
    gps: GpsSample | None
    battery: BatterySample | None = None


def pressure_altitude_m(pressure_pa: float) -> float:
    """ISA pressure altitude (m AMSL) of a static pressure, as a barometric altimeter reads it."""
    return (1.0 - (pressure_pa / 101325.0) ** (1.0 / 5.25588)) / 2.25577e-5


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure at an altitude (m AMSL), the inverse of pressure_altitude_m."""
    return 101325.0 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588
