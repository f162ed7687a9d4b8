"""One simulated vehicle in-process: QuadrotorSim physics flown by the Autopilot, in lockstep.

    v = SimVehicle("quad_x", seed=1)
    v.wait_ready()
    v.arm(); v.takeoff(5.0)
    v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=20)
    for _ in range(400):                       # OFFBOARD at the trajectory level, streamed at 50 Hz
        v.set_position_ned(5.0, 0.0, -5.0)
        v.run(0.02)
    print(v.truth_local(), v.estimate)

Setpoints can enter at any level: set_trajectory / set_position_ned / set_velocity_ned,
set_attitude, set_rates, set_rotors; as with PX4 they must stream (faster than 2 Hz). Time is
simulation time; nothing waits on the wall clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavfleet.autopilot import (
    AttitudeSetpoint,
    Autopilot,
    FlightMode,
    MissionItem,
    ParameterStore,
    RateSetpoint,
    Reply,
    RotorSetpoint,
    TrajectorySetpoint,
)
from mavfleet.autopilot.commander import Commander, CommanderStatus
from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.hal import SensorFrame
from mavfleet.autopilot.mathutil import NAN, Vec3
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.sitl.airframe import Airframe, autopilot_defaults, load_airframe
from mavfleet.sitl.disturbance import Disturbance, force_at
from mavfleet.sitl.failures import FailureModel
from mavfleet.sitl.physics_rate import DEFAULT_PHYSICS_RATE_HZ, check_physics_rate
from mavfleet.sitl.quadrotor import QuadrotorSim, TruthState
from mavfleet.sitl.sensors import EARTH_FIELD_NED_GAUSS


class CommandRefused(RuntimeError):
    """A command the autopilot refused; the message is its reason."""


def estimate_from_truth(truth: TruthState) -> Estimate:
    """Ground truth in the shape of the estimator's output (local frame = home)."""
    return Estimate(
        time_us=truth.time_us,
        position_ned_m=truth.position_ned_m,
        velocity_ned_m_s=truth.velocity_ned_m_s,
        quaternion=truth.quaternion,
        rates_frd_rad_s=truth.rates_frd_rad_s,
        attitude_valid=True,
        position_valid=True,
    )


@dataclass
class Trace:
    """Samples at the position-loop rate: time (s), truth in the autopilot frame, setpoints."""

    t: list[float] = field(default_factory=list)
    pos: list[Vec3] = field(default_factory=list)
    vel: list[Vec3] = field(default_factory=list)
    est_pos: list[Vec3] = field(default_factory=list)
    euler: list[Vec3] = field(default_factory=list)
    tilt: list[float] = field(default_factory=list)
    sp_pos: list[Vec3] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("t", "pos", "vel", "est_pos", "euler", "tilt", "sp_pos")}


class SimVehicle(CommanderStatus):
    def __init__(
        self,
        airframe: str | Path | Airframe = "quad_x",
        *,
        params: dict[str, float] | None = None,
        estimator: str = "ekf",
        trace: bool = True,
        outer_loop_phase: int = 0,
        plugins: dict[str, str] | None = None,
        disturbances: Sequence[Disturbance] = (),
        **physics: Any,
    ) -> None:
        """params: the autopilot's parameters at boot (over the airframe's autopilot.toml); estimator: "ekf", or
        "truth" to fly on ground truth; trace: keep a trace of the flight (Trace); outer_loop_phase: the
        Autopilot's (a live fleet spreads its vehicles' 50 Hz loops over the control ticks); plugins: level ->
        "module:Class", user controllers in place of built-in ones (mavfleet.autopilot.plugins);
        disturbances: forces on the vehicle, timed from when it armed (mavfleet.sitl.disturbance).

        physics: QuadrotorSim's keywords, the physical vehicle the autopilot does not know: home, wind, noise,
        seed, physics_rate_hz, start_ned_m, start_yaw_rad, mass_scale (the true mass as a multiple of the
        airframe's) and motor_scale (each rotor's full thrust as a multiple of the airframe's). Its sensors
        sample at the autopilot's control rate, IMU_GYRO_RATEMAX."""
        if estimator not in ("ekf", "truth"):
            raise ValueError(f"estimator must be 'ekf' or 'truth', got {estimator!r}")
        self.airframe = airframe if isinstance(airframe, Airframe) else load_airframe(airframe)
        self.params = ParameterStore(params, autopilot_defaults(self.airframe))
        rate = int(self.params["IMU_GYRO_RATEMAX"])
        check_physics_rate(physics.get("physics_rate_hz", DEFAULT_PHYSICS_RATE_HZ), rate)
        self.sim = QuadrotorSim(self.airframe, sensor_rate_hz=rate, **physics)
        home, physics_rate_hz = self.sim.home, self.sim.physics_rate_hz
        self.disturbances = tuple(disturbances)
        self._armed_at_us: int | None = None
        declination = math.atan2(EARTH_FIELD_NED_GAUSS[1], EARTH_FIELD_NED_GAUSS[0])
        self._declination = declination
        self._home = home
        self._physics_rate_hz = physics_rate_hz
        self._outer_loop_phase = outer_loop_phase
        self._plugins = dict(plugins or {})
        self.autopilot = Autopilot(self.params, declination, estimator, outer_loop_phase, self._plugins)
        self.estimator_name = estimator
        self._use_truth = estimator == "truth"
        if estimator == "truth":
            self.autopilot.set_truth_origin(home)
        self._steps_per_tick = physics_rate_hz // rate
        self._commands: list[float] = [0.0] * len(self.airframe.rotors)
        self._frame: SensorFrame | None = None  # this period's samples and estimate, between control's parts
        self._estimate: Estimate | None = None
        self._truth_frame = LocalTangentPlane(home)
        self._boot_down_m = self.sim.truth().position_ned_m[2]
        self._failures = FailureModel()
        self._origin_frame: LocalTangentPlane | None = self._truth_frame if estimator == "truth" else None
        self.trace = Trace() if trace else None
        self._tick = 0
        self._trace_every = rate // int(self.params["MPC_LOOP_HZ"])

    def reboot(self) -> None:
        """Restart the flight software as PX4 does on PREFLIGHT_REBOOT_SHUTDOWN: the parameters stay,
        everything else starts over (estimator, commander, missions), and the parameters read only
        at boot apply now: IMU_GYRO_RATEMAX (the control and sensor rate) and MPC_LOOP_HZ. The
        physics, the world and the simulation clock go on: the vehicle stands where it stood."""
        rate = int(self.params["IMU_GYRO_RATEMAX"])
        check_physics_rate(self._physics_rate_hz, rate)
        self.params.unsubscribe_all()
        self.sim.set_sensor_rate(rate)
        self.autopilot = Autopilot(self.params, self._declination, self.estimator_name, self._outer_loop_phase,
                                   self._plugins)  # fmt: skip
        if self.estimator_name == "truth":
            self.autopilot.set_truth_origin(self._home)
        self._steps_per_tick = self._physics_rate_hz // rate
        self._trace_every = max(1, rate // int(self.params["MPC_LOOP_HZ"]))
        self._armed_at_us = None
        self._failures = FailureModel()

    # -- stepping ----------------------------------------------------------------------------
    def tick(self) -> TruthState:
        """One control period: sensors -> autopilot -> physics."""
        self.control()
        self.step_physics()
        self.end_tick()
        return self.sim.truth()

    # A control period in parts, so that a fleet worker can run each part for all its vehicles in turn
    # (sitl.mavlink_vehicle.tick_all): sense, run_estimator and fly (together, control), step_physics, end_tick.
    # One vehicle's parts must run in this order.
    def control(self) -> None:
        """Sample the sensors and run the flight software: the rotor commands for this period."""
        self.sense()
        self.run_estimator()
        self.fly()

    def sense(self) -> None:
        """This period's sensor samples, with any failure the flight software was asked to inject."""
        frame = self.sim.sensors()
        failures = self.autopilot.commander.injected_failures
        model = self._failures
        self._frame = model.sensors(frame, failures) if failures or model.frozen else frame  # on most ticks, neither

    def run_estimator(self) -> None:
        """The state estimate from this period's samples (the autopilot's estimator), or the ground truth."""
        if self._use_truth:
            self._estimate = estimate_from_truth(self.sim.truth())
        else:
            self._estimate = self.autopilot.estimator.update(self._frame)

    def fly(self) -> None:
        """The flight software on this period's samples and estimate: the rotor commands."""
        commands = self.autopilot.update(self._frame, self._estimate)
        failures = self.autopilot.commander.injected_failures
        self._commands = self._failures.motors(commands, failures) if failures else commands
        if self.disturbances:
            self._disturb()

    def step_physics(self) -> None:
        """Hold the commands for one control period of physics steps."""
        self.sim.advance(self._commands, self._steps_per_tick)

    def end_tick(self) -> None:
        """The trace sample, and the reboot the flight software asked for."""
        if self.trace is not None and self._tick % self._trace_every == 0:
            self._record(self.sim.truth())
        self._tick += 1
        if self.autopilot.commander.reboot_requested:
            self.reboot()

    def _disturb(self) -> None:
        if self._armed_at_us is None:
            if not self.autopilot.armed:
                return
            self._armed_at_us = self.sim.time_us
        force = force_at(self.disturbances, (self.sim.time_us - self._armed_at_us) * 1e-6)
        if force != self.sim.disturbance_ned_n:
            self.sim.set_disturbance(force)

    def run(self, seconds: float) -> TruthState:
        truth = self.sim.truth()
        for _ in range(round(seconds * self.params["IMU_GYRO_RATEMAX"])):
            truth = self.tick()
        return truth

    def run_until(self, predicate: Callable[[], bool], timeout_s: float) -> float:
        """Step until predicate() holds; returns the simulation time (s) it took. Raises on timeout."""
        start = self.time_s
        n = round(timeout_s * self.params["IMU_GYRO_RATEMAX"])
        for _ in range(n):
            if predicate():
                return self.time_s - start
            self.tick()
        if predicate():
            return self.time_s - start
        raise TimeoutError(f"condition not met within {timeout_s} s of simulation time (mode {self.mode.label})")

    def wait_ready(self, timeout_s: float = 10.0) -> float:
        """Run until arming checks pass (estimator converged, GPS origin set)."""
        return self.run_until(lambda: not self.autopilot.commander.preflight_failures(), timeout_s)

    def crash(self, what: str) -> None:
        """An impact the world detected (mavfleet.sitl.world): the autopilot's failure detector stops the motors."""
        self.autopilot.commander.crash(what)

    # -- commands ------------------------------------------------------------------------------
    def _check(self, reply: Reply) -> Reply:
        if not reply.ok:
            raise CommandRefused(reply.reason)
        return reply

    def arm(self, force: bool = False) -> Reply:
        return self._check(self.autopilot.commander.arm(force))

    def disarm(self, force: bool = False) -> Reply:
        return self._check(self.autopilot.commander.disarm(force))

    def takeoff(self, altitude_m: float = NAN) -> Reply:
        return self._check(self.autopilot.commander.takeoff(altitude_m))

    def land(self) -> Reply:
        return self._check(self.autopilot.commander.set_mode(FlightMode.AUTO_LAND))

    def return_to_launch(self) -> Reply:
        return self._check(self.autopilot.commander.set_mode(FlightMode.AUTO_RTL))

    def hold(self) -> Reply:
        return self._check(self.autopilot.commander.set_mode(FlightMode.AUTO_LOITER))

    def fly_mission(self, items: list[MissionItem]) -> Reply:
        self._check(self.autopilot.commander.set_mission(items))
        return self._check(self.autopilot.commander.set_mode(FlightMode.AUTO_MISSION))

    def set_offboard(self, sp: TrajectorySetpoint | AttitudeSetpoint | RateSetpoint | RotorSetpoint) -> None:
        """Send an offboard setpoint at any level.

        As with PX4, setpoints must stream (faster than 2 Hz, COM_OF_LOSS_T at most between
        them): the vehicle switches to OFFBOARD at the first setpoint and fails safe when
        the stream stops.
        """
        cmd = self.autopilot.commander
        cmd.set_offboard_setpoint(sp)
        if cmd.mode is not FlightMode.OFFBOARD and cmd.offboard_stream_ok():
            self._check(cmd.set_mode(FlightMode.OFFBOARD))

    def start_offboard(self) -> Reply:
        """Switch to OFFBOARD now (MAVSDK's offboard.start()); refused without a setpoint stream."""
        return self._check(self.autopilot.commander.set_mode(FlightMode.OFFBOARD))

    def set_trajectory(self, sp: TrajectorySetpoint) -> None:
        self.set_offboard(sp)

    def set_position_ned(self, north: float, east: float, down: float, yaw_rad: float = NAN) -> None:
        self.set_offboard(TrajectorySetpoint.hold((north, east, down), yaw_rad))

    def set_velocity_ned(self, vn: float, ve: float, vd: float, yaw_rad: float = NAN, down_m: float = NAN) -> None:
        """Velocity setpoint; give down_m to hold an altitude while moving horizontally."""
        if math.isnan(down_m):
            self.set_offboard(TrajectorySetpoint(velocity_ned_m_s=(vn, ve, vd), yaw_rad=yaw_rad))
        else:
            self.set_offboard(TrajectorySetpoint((NAN, NAN, down_m), (vn, ve, 0.0), yaw_rad=yaw_rad))

    def set_attitude(self, quaternion, thrust: float) -> None:
        self.set_offboard(AttitudeSetpoint(tuple(quaternion), thrust))

    def set_rates(self, rates_frd_rad_s: Vec3, thrust: float) -> None:
        self.set_offboard(RateSetpoint(rates_frd_rad_s, thrust))

    def set_rotors(self, commands: list[float]) -> None:
        self.set_offboard(RotorSetpoint(tuple(commands)))

    # -- state -----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.sim.time_us * 1e-6

    @property
    def commander(self) -> Commander:
        return self.autopilot.commander  # a reboot builds another autopilot

    @property
    def landed(self) -> bool:
        return self.autopilot.land_detector.landed

    @property
    def truth(self) -> TruthState:
        return self.sim.truth()

    @property
    def estimate(self) -> Estimate | None:
        return self.autopilot.estimate

    def truth_local(self) -> Vec3:
        """Ground truth in the autopilot's local frame, NED m.

        North and east are measured from the autopilot's GPS origin; down from the boot
        point, which is what its barometric height is relative to (as PX4's local z).
        """
        frame = self._origin_frame
        if frame is None:
            origin = self.autopilot.estimator.origin
            if origin is None:
                frame = self._truth_frame
            else:
                frame = self._origin_frame = LocalTangentPlane(origin)
        t = self.sim.truth()
        n, e, _ = frame.to_ned(t.lat_deg, t.lon_deg, t.alt_m)
        return (n, e, t.position_ned_m[2] - self._boot_down_m)

    def _record(self, truth: TruthState) -> None:
        tr = self.trace
        est = self.autopilot.estimate
        sp = self.autopilot.status.trajectory
        tr.t.append(truth.time_us * 1e-6)
        tr.pos.append(self.truth_local())
        tr.vel.append(truth.velocity_ned_m_s)
        tr.est_pos.append(est.position_ned_m if est else (NAN, NAN, NAN))
        tr.euler.append(truth.euler_rad)
        tr.tilt.append(truth.tilt_rad)
        tr.sp_pos.append(sp.position_ned_m if sp else (NAN, NAN, NAN))
        tr.mode.append(self.mode.label)
