"""One simulated quadrotor: JSBSim rigid body, rotors, ground, wind and sensors.

    sim = QuadrotorSim("quad_x", home=GeodeticPoint(47.397742, 8.545594, 488.0), seed=1)
    truth = sim.step([0.55] * 4, 0.004)   # normalised rotor commands held for 4 ms
    frame = sim.sensors()                 # IMU every call; baro, mag, GPS at their own rates

Public quantities are SI, NED for position/velocity, body FRD for rates and forces,
quaternions [w, x, y, z]. Time is integer microseconds since boot.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import call
from pathlib import Path

import jsbsim
import numpy as np

from mavfleet.autopilot.hal import SensorFrame, Vec3
from mavfleet.autopilot.mathutil import GRAVITY, quat_from_euler
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME, GeodeticPoint, LocalTangentPlane
from mavfleet.sitl.airframe import Airframe, load_airframe
from mavfleet.sitl.battery import Battery
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, check_physics_rate
from mavfleet.sitl.sensors import NoiseConfig, SensorSuite
from mavfleet.sitl.units import FT_TO_M, M_TO_FT, N_TO_LBF, NM_TO_LBF_FT
from mavfleet.sitl.wind import WindConfig

log = logging.getLogger(__name__)

SETTLE_S = 0.3  # physics run before boot so the legs rest on the ground at t = 0


class SimulationDiverged(RuntimeError):
    """The physics produced a non-finite state; the message says when and which quantity."""


@dataclass(slots=True)  # built every tick: not frozen, which is slower to construct
class TruthState:
    """Ground truth at one instant."""

    time_us: int
    position_ned_m: Vec3  # relative to the home origin
    velocity_ned_m_s: Vec3
    euler_rad: Vec3  # roll, pitch, yaw
    rates_frd_rad_s: Vec3
    accel_frd_m_s2: Vec3  # specific force, what an ideal accelerometer reads
    lat_deg: float
    lon_deg: float
    alt_m: float  # above mean sea level
    rotor_rpm: tuple[float, ...]
    on_ground: bool

    @property
    def quaternion(self) -> tuple[float, float, float, float]:
        """[w, x, y, z], body FRD to NED."""
        return quat_from_euler(*self.euler_rad)

    @property
    def tilt_rad(self) -> float:
        """Angle between body z and the vertical."""
        roll, pitch, _ = self.euler_rad
        return math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch))))

    @property
    def speed_m_s(self) -> float:
        return math.sqrt(sum(v * v for v in self.velocity_ned_m_s))

    def ned_to_frd(self, v: Vec3) -> Vec3:
        """Rotate a NED vector into the body FRD frame."""
        w, x, y, z = quat_from_euler(*self.euler_rad)
        vx, vy, vz = v
        # R^T v for the body-to-NED rotation R of the quaternion
        return (
            (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y + w * z) * vy + 2 * (x * z - w * y) * vz,
            2 * (x * y - w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z + w * x) * vz,
            2 * (x * z + w * y) * vx + 2 * (y * z - w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
        )


@dataclass
class SimStats:
    """Counters of what the simulation had to correct."""

    rotor_commands_clamped: int = 0
    physics_steps: int = 0
    notes: list[str] = field(default_factory=list)


def _motor_scale(scale: tuple[float, ...] | None, n_rotors: int) -> tuple[float, ...]:
    if scale is None:
        return (1.0,) * n_rotors
    values = tuple(scale)
    if len(values) != n_rotors:
        raise ValueError(f"motor_scale needs one value per rotor ({n_rotors}), got {len(values)}")
    for i, k in enumerate(values):
        if isinstance(k, bool) or not isinstance(k, int | float) or not (math.isfinite(k) and 0 < k <= 1.5):
            raise ValueError(f"motor_scale[{i}] = {k!r}: must be a number in (0, 1.5]")
    return tuple(float(k) for k in values)


def _silence_jsbsim() -> None:
    jsbsim.FGJSBBase().debug_lvl = 0


class QuadrotorSim:
    """A JSBSim quadrotor with sensors; rotor commands in, truth and sensor samples out."""

    def __init__(
        self,
        airframe: str | Path | Airframe = "quad_x",
        home: GeodeticPoint = PX4_DEFAULT_HOME,
        wind: WindConfig | None = None,
        noise: NoiseConfig | None = None,
        seed: int = 0,
        physics_rate_hz: int = DEFAULT_PHYSICS_RATE_HZ,
        sensor_rate_hz: int = 250,
        start_ned_m: Vec3 = (0.0, 0.0, 0.0),
        start_yaw_rad: float = 0.0,
        mass_scale: float = 1.0,
        motor_scale: tuple[float, ...] | None = None,
    ) -> None:
        """mass_scale: the vehicle's true mass as a multiple of the airframe's (a payload at the CG that
        the flight software does not know of); must be > 0. motor_scale: each rotor's thrust at full
        command as a multiple of the airframe's (a worn motor or a chipped prop: its top speed drops
        by the square root), one per rotor in (0, 1.5]."""
        if not (isinstance(mass_scale, int | float) and math.isfinite(mass_scale) and mass_scale > 0):
            raise ValueError(f"mass_scale must be a number > 0, got {mass_scale!r}")
        self.mass_scale = float(mass_scale)
        self.motor_scale = _motor_scale(motor_scale, 4)
        self.airframe = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
        self.home = home
        self.wind = wind or WindConfig()
        self.noise = noise or NoiseConfig()
        self.seed = seed
        if not isinstance(sensor_rate_hz, int) or sensor_rate_hz <= 0:
            raise ValueError(f"sensor_rate_hz = {sensor_rate_hz!r}: must be an integer > 0 (Hz)")
        check_physics_rate(physics_rate_hz, sensor_rate_hz, tick_name="sensor_rate_hz")
        self.physics_rate_hz = physics_rate_hz
        self.physics_dt_us = 1_000_000 // physics_rate_hz
        self.plane = LocalTangentPlane(home)
        self.stats = SimStats()
        self.time_us = 0
        self._diverged: str | None = None
        self._rng = np.random.Generator(np.random.PCG64(seed))
        self._sensors = SensorSuite(self.noise, self._rng, sensor_rate_hz, self.plane)
        self.battery = Battery(self.airframe)
        self._undrained_us = 0
        self._fdm = self._build_fdm(start_ned_m, start_yaw_rad)
        self._bind_properties()
        p, q, r, ax, ay, az = map(call, self._get_imu)
        self._imu: tuple[Vec3, Vec3] = ((p, q, r), (ax * FT_TO_M, ay * FT_TO_M, az * FT_TO_M))
        self._truth: TruthState | None = None
        self.truth()  # a model that starts diverged fails here

    # -- construction -------------------------------------------------------------------
    def _build_fdm(self, start_ned_m: Vec3, start_yaw_rad: float) -> jsbsim.FGFDMExec:
        _silence_jsbsim()
        folder = self.airframe.folder
        fdm = jsbsim.FGFDMExec(str(folder.parent))
        fdm.set_debug_level(0)
        # before loading: JSBSim's filters (the motor lag) take their time step at load time
        fdm.set_dt(1.0 / self.physics_rate_hz)
        if not fdm.load_model_with_paths(folder.name, str(folder.parent), str(folder.parent), str(folder)):
            raise RuntimeError(f"JSBSim could not load airframe {folder}")
        fdm["simulation/randomseed"] = self.seed
        for i, (rotor, k) in enumerate(zip(self.airframe.rotors, self.motor_scale, strict=True)):
            if k != 1.0:
                fdm[f"rotors/rotor-{i + 1}/rpm-max"] = rotor.rpm_max * math.sqrt(k)
        if self.mass_scale != 1.0:
            payload_kg = (self.mass_scale - 1.0) * self.airframe.mass_kg
            fdm["inertia/pointmass-weight-lbs[0]"] = payload_kg * GRAVITY * N_TO_LBF
        start = self.plane.to_geodetic(*start_ned_m)
        fdm["ic/lat-geod-deg"] = start.lat_deg
        fdm["ic/long-gc-deg"] = start.lon_deg
        # home is the resting CG: the ground lies gear_depth below it
        fdm["ic/terrain-elevation-ft"] = (self.home.alt_m - self.airframe.gear_depth_m) * M_TO_FT
        fdm["ic/h-agl-ft"] = self.airframe.gear_depth_m * M_TO_FT
        fdm["ic/psi-true-deg"] = math.degrees(start_yaw_rad)
        for name in (
            "ic/u-fps",
            "ic/v-fps",
            "ic/w-fps",
            "ic/p-rad_sec",
            "ic/q-rad_sec",
            "ic/r-rad_sec",
        ):
            fdm[name] = 0.0
        if not fdm.run_ic():
            raise RuntimeError(f"JSBSim could not initialise airframe {folder}")
        self.wind.apply(fdm)  # after run_ic, which resets the atmosphere
        for _ in range(round(SETTLE_S * self.physics_rate_hz)):
            fdm.run()
        return fdm

    def _bind_properties(self) -> None:
        pm = self._fdm.get_property_manager()

        def node(name: str):
            found = pm.get_node(name)
            if found is None:
                raise RuntimeError(f"JSBSim property {name} missing in airframe {self.airframe.folder}")
            return found

        def getter(name: str):
            return node(name).get_double_value

        self._get = [
            getter(n)
            for n in (
                "position/lat-geod-deg",
                "position/long-gc-deg",
                "position/h-sl-meters",
                "velocities/v-north-fps",
                "velocities/v-east-fps",
                "velocities/v-down-fps",
                "attitude/phi-rad",
                "attitude/theta-rad",
                "attitude/psi-rad",
                "velocities/p-rad_sec",
                "velocities/q-rad_sec",
                "velocities/r-rad_sec",
                "accelerations/a-pilot-x-ft_sec2",
                "accelerations/a-pilot-y-ft_sec2",
                "accelerations/a-pilot-z-ft_sec2",
                "forces/fbz-gear-lbs",
            )
        ]
        self._get_imu = tuple(self._get[9:15])  # body rates and specific force, summed over each physics step
        self._get_state = (*self._get[:9], self._get[15])  # the rest of the truth, read once a control period
        n_rotors = len(self.airframe.rotors)
        self._get_rpm = [getter(f"rotors/rotor-{i + 1}/rpm") for i in range(n_rotors)]
        self._set_cmd = [node(f"rotors/rotor-{i + 1}/cmd-norm").set_double_value for i in range(n_rotors)]
        # the airframe's one disturbance force (LOCAL) and one contact moment (BODY) are their direction vectors,
        # north, east, down (lbf) and roll, pitch, yaw (lbf ft), at a magnitude of 1
        node("external_reactions/disturbance/magnitude").set_double_value(1.0)
        node("external_reactions/contact/magnitude-lbsft").set_double_value(1.0)
        self._set_disturbance = [node(f"external_reactions/disturbance/{c}").set_double_value for c in "xyz"]
        self._set_contact_moment = [node(f"external_reactions/contact/{c}").set_double_value for c in "lmn"]
        for setter in self._set_disturbance + self._set_contact_moment:
            setter(0.0)
        self.disturbance_ned_n: Vec3 = (0.0, 0.0, 0.0)
        self.contact_ned_n: Vec3 = (0.0, 0.0, 0.0)
        # called before every physics step while something may touch the vehicle (mavfleet.sitl.world)
        self.contact_hook: Callable[[], None] | None = None

    def air_velocity_ned_m_s(self) -> Vec3:
        """The air's velocity at the vehicle (NED m/s): the mean wind plus the turbulence."""
        f = self._fdm
        return tuple(f[f"atmosphere/total-wind-{a}-fps"] * FT_TO_M for a in ("north", "east", "down"))  # type: ignore[return-value]

    def set_disturbance(self, force_ned_n: Vec3) -> None:
        """An external force at the CG along local north, east, down (N), held until changed."""
        if not all(math.isfinite(f) for f in force_ned_n):
            raise ValueError(f"disturbance force must be finite, got {force_ned_n!r}")
        self.disturbance_ned_n = tuple(force_ned_n)  # type: ignore[assignment]
        self._write_external_force()

    def set_contact(self, force_ned_n: Vec3, moment_frd_nm: Vec3) -> None:
        """The world's contact force at the CG (local NED, N) and its moment about the CG (body FRD, N m),
        held until changed: mavfleet.sitl.world writes them before each physics step of a contact."""
        self.contact_ned_n = force_ned_n
        self._write_external_force()
        for setter, m in zip(self._set_contact_moment, moment_frd_nm, strict=True):
            setter(m * NM_TO_LBF_FT)

    def _write_external_force(self) -> None:
        for setter, d, c in zip(self._set_disturbance, self.disturbance_ned_n, self.contact_ned_n, strict=True):
            setter((d + c) * N_TO_LBF)

    def state_now(self) -> tuple[float, float, float, Vec3, Vec3, Vec3]:
        """The state after the last physics step, read from JSBSim (not the last control tick's truth): lat,
        lon (deg), alt (m AMSL), velocity (NED m/s), roll, pitch, yaw (rad), body rates (FRD rad/s)."""
        g = self._get
        return (g[0](), g[1](), g[2](), (g[3]() * FT_TO_M, g[4]() * FT_TO_M, g[5]() * FT_TO_M),
                (g[6](), g[7](), g[8]()), (g[9](), g[10](), g[11]()))  # fmt: skip

    def set_sensor_rate(self, sensor_rate_hz: int) -> None:
        """Sample the sensors at another rate from now on (a rebooted autopilot's IMU_GYRO_RATEMAX)."""
        check_physics_rate(self.physics_rate_hz, sensor_rate_hz, tick_name="sensor_rate_hz")
        self._sensors = SensorSuite(self.noise, self._rng, sensor_rate_hz, self.plane)

    def inject_divergence(self) -> None:
        """Make the physics diverge from the next step on (a NaN force at the CG): for fault-isolation
        tests, so the real divergence check (SimulationDiverged) is what stops the vehicle."""
        for setter in self._set_disturbance:
            setter(math.nan)

    # -- stepping -------------------------------------------------------------------------
    def step(self, rotor_commands, dt: float) -> TruthState:  # sequence of 4 floats
        """Hold normalised rotor commands (0..1, rpm = cmd * rpm_max) for dt seconds; return the truth.

        dt must be a whole number of physics periods. Commands that are NaN or outside [0, 1]
        are clamped (NaN to 0) and counted in `stats.rotor_commands_clamped`.
        """
        steps = dt * self.physics_rate_hz
        n = round(steps)
        if n < 1 or abs(steps - n) > 1e-6:
            raise ValueError(f"dt={dt!r} s is not a whole number of physics periods (1/{self.physics_rate_hz} s)")
        return self.step_n(rotor_commands, n)

    def step_n(self, rotor_commands, n: int) -> TruthState:
        """Hold rotor commands for n physics periods; return the truth."""
        self.advance(rotor_commands, n)
        return self.truth()

    def advance(self, rotor_commands, n: int) -> None:
        """Hold rotor commands for n physics periods, as step_n, without reading the truth: truth() reads it
        from JSBSim when it is first asked for, before the next step. On most control ticks only the IMU is
        sampled, which needs the rates and specific force summed here, not the 14 other properties (read on
        42 % of a hovering fleet vehicle's ticks). Not reading them saved about 1 % of its tick (tools.bench.ab:
        0.998 and 0.989, four rounds each).

        The rates and specific force are checked for NaN here on every control period (a NaN force shows in the
        specific force at once: tests/sitl/test_tick_all.py); the rest of the state wherever the truth is read, at the
        barometer's rate at least (50 Hz by default)."""
        if self._diverged:
            raise SimulationDiverged(self._diverged)
        self._write_commands(rotor_commands)
        run = self._fdm.run
        gp, gq, gr, gx, gy, gz = self._get_imu
        sp = sq = sr = sx = sy = sz = 0.0
        hook = self.contact_hook
        for _ in range(n):  # the IMU integrates over the period, as a real one's delta-angle and delta-velocity
            if hook is not None:
                hook()
            run()
            sp += gp()
            sq += gq()
            sr += gr()
            sx += gx()
            sy += gy()
            sz += gz()
        self.time_us += n * self.physics_dt_us
        self.stats.physics_steps += n
        k = FT_TO_M / n
        self._imu = (sp / n, sq / n, sr / n), (sx * k, sy * k, sz * k)
        self._truth = None
        if not math.isfinite(sp + sq + sr + sx + sy + sz):
            self.truth()  # names every value that is not finite
        self._undrained_us += n * self.physics_dt_us

    def _write_commands(self, commands) -> None:
        if len(commands) != len(self._set_cmd):
            raise ValueError(f"expected {len(self._set_cmd)} rotor commands, got {len(commands)}")
        # not strict: the lengths are checked above, and the keyword slows this loop
        for setter, c in zip(self._set_cmd, commands):  # noqa: B905
            setter(c if 0.0 <= c <= 1.0 else self._clamp(c))  # the test fails for NaN too

    def _clamp(self, c: float) -> float:
        """A command outside [0, 1], or NaN, clamped (NaN to 0) and counted (_write_commands checks the range)."""
        self._report_clamp(c)
        return 0.0 if c != c else min(1.0, max(0.0, c))

    def _report_clamp(self, value: float) -> None:
        self.stats.rotor_commands_clamped += 1
        count = self.stats.rotor_commands_clamped
        if count == 1 or count % 1000 == 0:
            msg = f"t={self.time_us / 1e6:.3f} s: rotor command {value!r} outside [0, 1] clamped ({count} so far)"
            log.warning(msg)
            self.stats.notes.append(msg)

    def _read_truth(self, rates: Vec3, acc: Vec3) -> TruthState:
        """The state now, with rates (rad/s) and acc, the specific force (m/s^2), body FRD, as the IMU gives them:
        step_n passes their averages over the last step (what an IMU integrates).

        The average matters: the airframe chatters from one physics step to the next (JSBSim's gear
        friction on the ground, the rate loop in the air), and a sample taken every few steps catches one
        phase of it only, which the IMU would read as a false acceleration and rate and the attitude estimate
        would integrate.
        """
        lat, lon, alt, vn, ve, vd, roll, pitch, yaw, gear = map(call, self._get_state)
        vel = (vn * FT_TO_M, ve * FT_TO_M, vd * FT_TO_M)
        p, q, r = rates
        ax, ay, az = acc
        # one sum of scalars: cheaper than sum() of each tuple
        if not math.isfinite(lat + lon + alt + vn + ve + vd + roll + pitch + yaw + p + q + r + ax + ay + az):
            self._fail(lat, lon, alt, roll, pitch, yaw, vel, rates, acc)
        # positional, in the order of the fields: built every tick, and keywords are slower
        return TruthState(
            self.time_us,
            self.plane.to_ned(lat, lon, alt),  # position_ned_m
            vel,
            (roll, pitch, yaw),  # euler_rad
            rates,
            acc,
            lat,
            lon,
            alt,
            tuple(map(call, self._get_rpm)),  # rotor_rpm
            gear != 0.0,  # on_ground
        )

    def _fail(self, lat, lon, alt, roll, pitch, yaw, vel, rates, acc) -> None:
        named = {
            "latitude": lat,
            "longitude": lon,
            "altitude": alt,
            "roll": roll,
            "pitch": pitch,
            "yaw": yaw,
            "velocity north": vel[0],
            "velocity east": vel[1],
            "velocity down": vel[2],
            "roll rate": rates[0],
            "pitch rate": rates[1],
            "yaw rate": rates[2],
            "acceleration x": acc[0],
            "acceleration y": acc[1],
            "acceleration z": acc[2],
        }
        bad = [f"{k} = {v!r}" for k, v in named.items() if not math.isfinite(v)]
        self._diverged = f"simulation diverged at t={self.time_us / 1e6:.3f} s: {', '.join(bad)}"
        self.stats.notes.append(self._diverged)
        raise SimulationDiverged(self._diverged)

    def _drain_battery(self) -> None:
        """Charge drawn since the last sample, at the rotor speeds now (they change slowly against 20 ms)."""
        self.battery.drain(self.truth().rotor_rpm, self._undrained_us * 1e-6)
        self._undrained_us = 0

    # -- outputs --------------------------------------------------------------------------
    def truth(self) -> TruthState:
        """The ground truth after the last physics step."""
        truth = self._truth
        if truth is None:
            truth = self._truth = self._read_truth(*self._imu)
        return truth

    def sensors(self) -> SensorFrame:
        """Sensor samples at the current time: IMU always, the others when due."""
        rates, acc = self._imu
        frame = self._sensors.sample(self.time_us, rates, acc, self.truth)
        if frame.baro is not None:  # the power monitor is sampled with the barometer (50 Hz)
            self._drain_battery()
            frame.battery = self.battery.sample(self.time_us)
        return frame

    @property
    def fdm(self) -> jsbsim.FGFDMExec:
        """The underlying JSBSim instance (English units) for experiments beyond this API."""
        return self._fdm
