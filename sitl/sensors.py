"""Sensor models with seeded noise: IMU, barometer, magnetometer, GPS.

Each model turns the ground truth at a sample time into what the real sensor would report.
Defaults follow the PX4 Gazebo sensor plugins (ADIS16448-class IMU) and u-blox M8-class
GPS short-term noise; `NoiseConfig.zero()` gives perfect sensors.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace

import numpy as np

from mavfleet.autopilot.hal import BaroSample, GpsSample, ImuSample, MagSample, SensorFrame, Vec3
from mavfleet.logs.geodesy import LocalTangentPlane

# Earth magnetic field in NED (gauss), roughly Zurich (WMM): 48 uT horizontal, 43 uT down.
EARTH_FIELD_NED_GAUSS = (0.216, 0.016, 0.424)


def isa_pressure_pa(alt_m: float) -> float:
    """ISA static pressure at an altitude (m AMSL): what a barometer at that altitude senses.

    The inverse of mavfleet.autopilot.hal.pressure_altitude_m, the altimeter's reading.
    """
    return 101325.0 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588


# GPS error presets: the white noise stays as NoiseConfig's defaults (5 cm horizontal, 10 cm vertical),
# a first-order Gauss-Markov walk is added with the correlation time of PX4's SITL GPS model (60 s).
#   rtk:      RTK fixed, 1 cm horizontal and 2 cm vertical: u-blox ZED-F9P's RTK accuracy is given as
#             0.01 m + 1 ppm (horizontal, CEP) and 0.01 m + 1 ppm vertical (a few cm at baselines of km).
#   standard: a single-frequency receiver without corrections: 1 m horizontal, 2 m vertical 1-sigma,
#             about u-blox M8/M9's 1.5-2.5 m CEP. Each vehicle's walk is independent, which is
#             pessimistic for a formation: receivers metres apart share much of their error.
GPS_PRESETS: dict[str, dict[str, float]] = {
    "default": {},
    "rtk": {"gps_walk_h_m": 0.01, "gps_walk_v_m": 0.02, "gps_walk_tau_s": 60.0},
    "standard": {"gps_walk_h_m": 1.0, "gps_walk_v_m": 2.0, "gps_walk_tau_s": 60.0},
}


@dataclass(frozen=True)
class NoiseConfig:
    """Sensor noise and timing. Densities are continuous-time; the discrete sigma is density*sqrt(rate)."""

    gyro_noise_density: float = 1.8665e-4  # rad/s/sqrt(Hz)
    gyro_bias_sigma: float = 0.003  # rad/s, turn-on bias
    gyro_bias_walk: float = 3.8785e-5  # rad/s^2/sqrt(Hz)
    accel_noise_density: float = 1.86e-3  # m/s^2/sqrt(Hz)
    accel_bias_sigma: float = 0.03  # m/s^2, turn-on bias
    accel_bias_walk: float = 6.0e-5  # m/s^3/sqrt(Hz)
    baro_rate_hz: float = 50.0
    baro_noise_m: float = 0.05  # white altitude noise
    mag_rate_hz: float = 50.0
    mag_noise_gauss: float = 0.003
    gps_rate_hz: float = 10.0
    gps_latency_s: float = 0.1  # delivery delay after the time of validity
    gps_noise_h_m: float = 0.05  # white horizontal position noise (1 sigma)
    gps_noise_v_m: float = 0.1
    gps_vel_noise_m_s: float = 0.03
    # a slow position error on top of the white noise: first-order Gauss-Markov, sigma (m) and
    # correlation time (s), what receivers show as a wandering fix (0: none)
    gps_walk_h_m: float = 0.0
    gps_walk_v_m: float = 0.0
    gps_walk_tau_s: float = 60.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"noise.{f.name} must be a finite number >= 0, got {value!r}")
        for name in ("baro_rate_hz", "mag_rate_hz", "gps_rate_hz"):
            if not 0 < getattr(self, name) <= 1000:
                raise ValueError(f"noise.{name} must be in (0, 1000] Hz, got {getattr(self, name)!r}")
        if self.gps_latency_s > 1.0:
            raise ValueError(f"noise.gps_latency_s must be <= 1 s, got {self.gps_latency_s!r}")
        if self.gps_walk_tau_s <= 0:
            raise ValueError(f"noise.gps_walk_tau_s must be > 0 s, got {self.gps_walk_tau_s!r}")

    @classmethod
    def with_gps(cls, preset: str) -> NoiseConfig:
        """Default sensors with one of the GPS_PRESETS (a slow position walk on top of the white noise)."""
        if preset not in GPS_PRESETS:
            raise ValueError(f"gps preset {preset!r}: must be one of {', '.join(GPS_PRESETS)}")
        return replace(cls(), **GPS_PRESETS[preset])

    @classmethod
    def zero(cls) -> NoiseConfig:
        """Noise-free, bias-free sensors (rates and GPS latency kept)."""
        rates = {"baro_rate_hz", "mag_rate_hz", "gps_rate_hz", "gps_latency_s", "gps_walk_tau_s"}
        return replace(cls(), **{f.name: 0.0 for f in fields(cls) if f.name not in rates})


class NormalStream:
    """Standard normal draws from a seeded generator, handed out one float at a time.

    Drawing in blocks keeps the per-sample cost to an index, and the sequence depends only
    on the seed and the order of draws.
    """

    def __init__(self, rng: np.random.Generator, block: int = 512) -> None:
        self._rng = rng
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def __call__(self) -> float:
        if self._i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            self._i = 0
        v = self._buf[self._i]
        self._i += 1
        return v


class ImuErrorStream:
    """Gyro and accelerometer errors (turn-on bias + bias random walk + white noise) per IMU sample.

    Computed in numpy blocks of `block` samples; each call hands out one row
    (gyro x, y, z in rad/s, accel x, y, z in m/s^2). The bias at any time is kept in `bias`.

    A block is one flat list of floats, not a tuple per row: tuples live in the garbage collector's
    youngest generation until its next pass, and a fleet worker's blocks (256 rows per vehicle) made
    every such pass traverse thousands of them, a 4 ms pause in a 32-vehicle worker. A row's tuple is
    made when it is asked for (zip over one iterator of the list, six at a time), and freed when let go.
    """

    def __init__(self, noise: NoiseConfig, rng: np.random.Generator, rate_hz: float, block: int = 256) -> None:
        dt = 1.0 / rate_hz
        self._rng = rng
        self._block = block
        self._walk = np.array([noise.gyro_bias_walk] * 3 + [noise.accel_bias_walk] * 3) * math.sqrt(dt)
        self._white = np.array([noise.gyro_noise_density] * 3 + [noise.accel_noise_density] * 3) * math.sqrt(rate_hz)
        turn_on = np.array([noise.gyro_bias_sigma] * 3 + [noise.accel_bias_sigma] * 3)
        self.bias = turn_on * rng.standard_normal(6)
        self._rows: Iterator[tuple[float, ...]] = iter(())  # the block's rows still to hand out
        self._refill()
        # start at a seeded row, so the vehicles of a fleet do not all refill on the same tick
        for _ in range(int(rng.integers(0, block))):
            next(self._rows)

    def __call__(self) -> tuple[float, ...]:
        # a tuple from an iterator: cheaper than a list slice at a counted index
        row = next(self._rows, None)
        if row is None:
            self._refill()
            row = next(self._rows)
        return row

    def _refill(self) -> None:
        draws = self._rng.standard_normal((self._block, 12))
        biases = self.bias + np.cumsum(draws[:, :6] * self._walk, axis=0)
        self.bias = biases[-1].copy()
        values = (biases + draws[:, 6:] * self._white).ravel().tolist()  # the rows end to end, six values each
        self._rows = zip(*[iter(values)] * 6)  # noqa: B905 - 6 x block values: the rows come out whole


class SensorSuite:
    """All sensors of one vehicle, sampled from ground truth at the control rate."""

    def __init__(
        self,
        noise: NoiseConfig,
        rng: np.random.Generator,
        imu_rate_hz: float,
        plane: LocalTangentPlane,
    ) -> None:
        self.noise = noise
        self._plane = plane
        imu_rng, other_rng, phase_rng = rng.spawn(3)
        self._imu_errors = ImuErrorStream(noise, imu_rng, imu_rate_hz)
        self._n = NormalStream(other_rng)
        self._baro_period_us = round(1e6 / noise.baro_rate_hz)
        self._mag_period_us = round(1e6 / noise.mag_rate_hz)
        self._gps_period_us = round(1e6 / noise.gps_rate_hz)
        self._gps_latency_us = round(noise.gps_latency_s * 1e6)
        # slower sensors start at a seeded phase, as real ones are not in step with boot
        ms = 1000
        self._next_baro_us = int(phase_rng.integers(0, self._baro_period_us // ms)) * ms
        self._next_mag_us = int(phase_rng.integers(0, self._mag_period_us // ms)) * ms
        self._next_gps_us = int(phase_rng.integers(0, self._gps_period_us // ms)) * ms
        self._gps_queue: deque[GpsSample] = deque()
        self._gps_out_us = math.inf  # when the oldest queued fix is delivered (us); none queued: never
        self._walk: np.ndarray | None = None  # the GPS walk (N, E, D m), drawn apart so default noise is unchanged
        if noise.gps_walk_h_m > 0 or noise.gps_walk_v_m > 0:
            (self._walk_rng,) = rng.spawn(1)
            self._walk_sigma = np.array([noise.gps_walk_h_m, noise.gps_walk_h_m, noise.gps_walk_v_m])
            self._walk_pole = math.exp(-1.0 / noise.gps_rate_hz / noise.gps_walk_tau_s)
            self._walk = self._walk_sigma * self._walk_rng.standard_normal(3)

    def sample(self, t: int, rates: Vec3, accel: Vec3, truth: Callable) -> SensorFrame:
        """The samples at time t (us): the IMU's from the body rates (rad/s) and specific force (m/s^2, FRD)
        the physics averaged over the period, the others from truth() (a sitl.quadrotor.TruthState) when due:
        most ticks need no more."""
        ep, eq, er, ex, ey, ez = self._imu_errors()
        p, q, r = rates
        ax, ay, az = accel
        return SensorFrame(
            ImuSample(t, (p + ep, q + eq, r + er), (ax + ex, ay + ey, az + ez)),
            self._baro(truth()) if t >= self._next_baro_us else None,
            self._mag(truth()) if t >= self._next_mag_us else None,
            self._gps(truth()) if t >= self._next_gps_us or t >= self._gps_out_us else None,
        )

    def _baro(self, truth) -> BaroSample:
        self._next_baro_us += self._baro_period_us
        alt = truth.alt_m + self.noise.baro_noise_m * self._n()
        return BaroSample(truth.time_us, isa_pressure_pa(alt), 15.0 - 0.0065 * truth.alt_m)

    def _mag(self, truth) -> MagSample:
        self._next_mag_us += self._mag_period_us
        bx, by, bz = truth.ned_to_frd(EARTH_FIELD_NED_GAUSS)
        s = self.noise.mag_noise_gauss
        n = self._n
        return MagSample(truth.time_us, (bx + s * n(), by + s * n(), bz + s * n()))

    def _gps(self, truth) -> GpsSample | None:
        t = truth.time_us
        queue = self._gps_queue
        if t >= self._next_gps_us:
            self._next_gps_us += self._gps_period_us
            queue.append(self._gps_measure(truth))
        fix = queue.popleft() if queue[0].time_us + self._gps_latency_us <= t else None
        self._gps_out_us = queue[0].time_us + self._gps_latency_us if queue else math.inf
        return fix

    def _gps_measure(self, truth) -> GpsSample:
        nz = self.noise
        n = self._n
        north, east, down = truth.position_ned_m
        if self._walk is not None:
            a = self._walk_pole
            self._walk = a * self._walk + self._walk_sigma * math.sqrt(1 - a * a) * self._walk_rng.standard_normal(3)
            north, east, down = north + self._walk[0], east + self._walk[1], down + self._walk[2]
        lat, lon, alt = self._plane.to_geodetic(
            north + nz.gps_noise_h_m * n(),
            east + nz.gps_noise_h_m * n(),
            down + nz.gps_noise_v_m * n(),
        ).astuple()
        vn, ve, vd = truth.velocity_ned_m_s
        sv = nz.gps_vel_noise_m_s
        return GpsSample(
            truth.time_us,
            lat,
            lon,
            alt,
            (vn + sv * n(), ve + sv * n(), vd + sv * n()),
            eph_m=max(math.hypot(nz.gps_noise_h_m, nz.gps_walk_h_m), 0.01),
            epv_m=max(math.hypot(nz.gps_noise_v_m, nz.gps_walk_v_m), 0.01),
            fix_type=3,
            satellites=14,
            speed_accuracy_m_s=max(sv, 0.01),
        )  # hdop/vdop: the defaults, a 14-satellite open-sky geometry (u-blox M8/M9 report 0.7-1.0 / 1.0-1.5)
