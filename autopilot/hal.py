"""The flight software's hardware abstraction: the records it consumes and produces.

As PX4's modules share uORB messages, the autopilot sees its hardware only through these:
a SensorFrame in at every control tick, RotorCommands out. Whatever produces them (the SITL
world in mavfleet.sitl, or a driver on a real vehicle) imports them from here; the autopilot
knows nothing of who that is. Vectors are plain tuples of floats (cheap to build at the
control rate; the records are not frozen for the same reason: treat them as read-only);
frames are body FRD for inertial sensors and NED for GPS velocity. Times are microseconds
since boot (simulation time in SITL).
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
RotorCommands = list[float]  # one normalised command (0 = stopped, 1 = full thrust) per rotor, in airframe order


@dataclass(slots=True)  # built every tick: not frozen, which is slower to construct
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
    hdop: float = 0.8  # dilution of precision (unitless): the satellite geometry, not an accuracy
    vdop: float = 1.2
    speed_accuracy_m_s: float = 0.3  # 1 sigma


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
    """ISA pressure altitude (m AMSL) of a static pressure, as a barometric altimeter driver reads it."""
    return (1.0 - (pressure_pa / 101325.0) ** (1.0 / 5.25588)) / 2.25577e-5
