"""The flight software of one vehicle: sensor frames in, rotor commands out.

    ap = Autopilot(params)                # params: the airframe's CA_ROTOR*, MPC_THR_HOVER, gains
    commands = ap.update(sensor_frame)    # call at IMU_GYRO_RATEMAX

One update runs: estimator -> (every MPC loop period) commander, navigator and position
control -> attitude control -> rate control -> mixer. Offboard setpoints may enter at any
level of the cascade (trajectory, attitude, rates, rotors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from mavfleet.autopilot.commander import Commander, CommanderStatus, OffboardSetpoint
from mavfleet.autopilot.control import (
    AttitudeController,
    HoverThrustEstimator,
    Mixer,
    PositionController,
    RateController,
    outer_loop,
)
from mavfleet.autopilot.control.inner_loop import attitude_to_motors
from mavfleet.autopilot.control.takeoff import TakeoffHandling, TakeoffState, wants_takeoff
from mavfleet.autopilot.estimator import Estimate, Estimator
from mavfleet.autopilot.estimator import pipeline as estimator_pipeline
from mavfleet.autopilot.events import Event, Severity
from mavfleet.autopilot.hal import BaroSample, BatterySample, GpsSample, ImuSample, MagSample, SensorFrame
from mavfleet.autopilot.imu_status import ImuStatus
from mavfleet.autopilot.jit import compile_ahead, direct
from mavfleet.autopilot.land_detector import LandDetector
from mavfleet.autopilot.mathutil import GRAVITY, quat_from_euler, yaw_from_quat
from mavfleet.autopilot.modes import FlightMode
from mavfleet.autopilot.params import ParameterError, ParameterStore
from mavfleet.autopilot.plugins import Plugins
from mavfleet.autopilot.setpoints import AttitudeSetpoint, RateSetpoint, RotorSetpoint, TrajectorySetpoint
from mavfleet.logs.geodesy import GeodeticPoint


class AutopilotFault(RuntimeError):
    """The flight software met a state it cannot fly with (non-finite estimate)."""


DESCEND_SP_M_S = 0.1  # a velocity setpoint this far down (m/s, NED) asks for a descent
DESCEND_SP_BELOW_M = 0.3  # a position setpoint this far below the vehicle (m) asks for one too
_attitude_to_motors = direct(attitude_to_motors)  # every control tick: past numba's dispatcher


def compile_for_flight() -> None:
    """Load every compiled law a flight calls, for a flight's argument types (compile them on a cold cache): the
    estimator's IMU step, the attitude-to-motors cascade and the outer loop's laws. A vehicle otherwise loads each
    when it first needs it, and the first load sets numba up: 0.2 s, a second after boot (the estimator's first
    step), which a live fleet's clock cannot wait for. A fleet worker calls this before it says it is ready."""
    estimator_pipeline.compile_for_flight()
    outer_loop.compile_for_flight()
    est = Estimate(0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, True)
    Autopilot(ParameterStore())._attitude_to_motors(AttitudeSetpoint((1.0, 0.0, 0.0, 0.0), 0.5), est)


@dataclass(slots=True)  # built every tick: not frozen, which is slower to construct
class ControlStatus:
    """The cascade's last setpoints, for logs and analysis."""

    trajectory: TrajectorySetpoint | None
    attitude: AttitudeSetpoint | None
    rates_sp: tuple[float, float, float]
    thrust: float
    commands: tuple[float, ...]


class Autopilot(CommanderStatus):
    def __init__(
        self,
        params: ParameterStore | None = None,
        declination_rad: float = 0.0,
        estimator_name: str = "ekf",
        outer_loop_phase: int = 0,
        plugins: dict[str, str] | None = None,
    ) -> None:
        """outer_loop_phase: control ticks by which the MPC_LOOP_HZ loop is offset, so that a fleet's vehicles
        stepped together do not all run it on the same tick. plugins: level -> "module:Class", user
        controllers in place of the built-in ones (mavfleet.autopilot.plugins)."""
        self.params = params or ParameterStore()
        p = self.params
        if p["IMU_GYRO_RATEMAX"] % p["MPC_LOOP_HZ"]:
            raise ParameterError(
                f"IMU_GYRO_RATEMAX ({p['IMU_GYRO_RATEMAX']}) must be a multiple of MPC_LOOP_HZ ({p['MPC_LOOP_HZ']})"
            )
        compile_ahead(outer_loop.WARM_UP)  # first: the helper compiles while this process boots
        self.estimator = Estimator(declination_rad)
        self.commander = Commander(p)
        self.commander.origin_alt_m = lambda: o.alt_m if (o := self.origin) is not None else None
        self.position_control = PositionController(p)
        self.attitude_control = AttitudeController(p)
        self.rate_control = RateController(p)
        self.mixer = Mixer(p)
        self.rotor_count = self.mixer.rotor_count
        self.hover_thrust = HoverThrustEstimator(p)
        self.plugins = Plugins(plugins or {}, p, lambda text: self.commander.report(Severity.CRITICAL, text))
        self._plugged = bool(plugins)  # without plug-ins the control tick never looks for one
        self.land_detector = LandDetector(self.hover_thrust.hover_thrust, p["MPC_THR_MIN"])
        self.takeoff = TakeoffHandling(p)
        self._ramping = False  # the takeoff ramp runs: the rotors do not go below idle
        self._descending = False  # the last setpoint asked the vehicle down
        self.estimate: Estimate | None = None
        self.last_gps: GpsSample | None = None
        self.last_imu: ImuSample | None = None
        self.last_mag: MagSample | None = None
        self.imu_status = ImuStatus()
        self.last_baro: BaroSample | None = None
        self.last_battery: BatterySample | None = None
        self.status = ControlStatus(None, None, (0.0, 0.0, 0.0), 0.0, (0.0,) * self.rotor_count)
        self._tick = outer_loop_phase
        self._outer_every = p["IMU_GYRO_RATEMAX"] // p["MPC_LOOP_HZ"]
        self._dt = 1.0 / p["IMU_GYRO_RATEMAX"]
        self._att_sp: AttitudeSetpoint | None = None
        self._last_accel: tuple[float, float, float] | None = None
        self._traj_sp: TrajectorySetpoint | None = None
        self._inner_loop_constants = self._inner_loop_arguments()
        p.subscribe(self._on_param)
        self.estimator_name = estimator_name
        self._truth_origin: GeodeticPoint | None = None
        source = "ground truth" if estimator_name == "truth" else "ekf (IMU+mag attitude, GPS+baro+IMU position)"
        self.commander.report(Severity.INFO, f"Estimator: {source}")

    def _on_param(self, name: str, value: float) -> None:
        if name in ("IMU_GYRO_RATEMAX", "MPC_LOOP_HZ"):
            return  # loop rates take effect at the next boot, as in PX4
        if name.startswith(("CA_ROTOR", "THR_MDL_FAC")):
            self.mixer.apply_params(self.params)
        if name.startswith(("HTE_", "MPC_THR_HOVER", "MPC_USE_HTE")):
            self.hover_thrust.apply_params(self.params)
            if name == "MPC_THR_HOVER":
                self.hover_thrust.reset()
        for c in (self.position_control, self.attitude_control, self.rate_control, self.takeoff):
            c.apply_params(self.params)
        self.land_detector.min_thrust = self.params["MPC_THR_MIN"]
        self._inner_loop_constants = self._inner_loop_arguments()

    def _inner_loop_arguments(self) -> tuple:
        """control.inner_loop's arguments that only parameters change: the period, the gains, the allocation."""
        ac, rc, mixer = self.attitude_control, self.rate_control, self.mixer
        return (self._dt, ac.gain, ac.yaw_weight, ac.rate_max, rc.state, rc._gains, mixer._mix, mixer._thrust_model)

    # -- the loop ---------------------------------------------------------------------------
    def update(self, frame: SensorFrame, estimate: Estimate | None = None) -> list[float]:
        """One control tick. `estimate`: this tick's estimate when the caller has it (the estimator's own output
        for this frame, as sitl.vehicle.SimVehicle.run_estimator gives it, or ground truth); None: the estimator
        runs here."""
        est = self.estimator.update(frame) if estimate is None else estimate
        imu = self.last_imu = frame.imu
        self._last_accel = imu.accel_m_s2
        self.imu_status.update(imu.accel_m_s2, imu.gyro_rad_s, self._dt)
        if frame.mag is not None:
            self.last_mag = frame.mag
        if frame.gps is not None:
            self.last_gps = frame.gps
        if frame.baro is not None:
            self.last_baro = frame.baro
        if frame.battery is not None:
            self.last_battery = frame.battery
            self.commander.observe_battery(frame.battery.remaining)
        n, e, d = est.position_ned_m
        vn, ve, vd = est.velocity_ned_m_s
        w, x, y, z = est.quaternion
        if not math.isfinite(n + e + d + vn + ve + vd + w + x + y + z):  # one sum of scalars: half of three sum()s
            raise AutopilotFault(f"t={est.time_us / 1e6:.3f} s: estimate became non-finite: {est}")
        self.estimate = est
        cmd = self.commander
        if self._tick % self._outer_every == 0:
            self._outer_loop(est)
        self._tick += 1
        if not cmd.armed:
            test = cmd.motor_test_command(self.rotor_count)
            return self._output(None, (0.0, 0.0, 0.0), 0.0, test or [0.0] * self.rotor_count)
        if self.land_detector.landed and (self._idle_on_ground() or not self.takeoff.taken_off):
            self._reset_integrators()
            idle = self.params["MOT_SPIN_IDLE"]
            return self._output(None, (0.0, 0.0, 0.0), 0.0, [idle] * self.rotor_count)
        sp = cmd.offboard_setpoint if cmd.mode is FlightMode.OFFBOARD else None
        if isinstance(sp, RotorSetpoint):
            return self._output(None, (0.0, 0.0, 0.0), 0.0, list(sp.commands))
        if isinstance(sp, RateSetpoint):
            rates_sp, thrust = sp.rates_frd_rad_s, sp.thrust
        else:
            att = sp if isinstance(sp, AttitudeSetpoint) else self._att_sp
            if att is None:
                att = AttitudeSetpoint(quat_from_euler(0.0, 0.0, yaw_from_quat(est.quaternion)), 0.0)
            if not self._plugged:
                return self._attitude_to_motors(att, est)
            rates_sp = self._attitude(att, est)
            thrust = att.thrust
        torque = self._rate(rates_sp, est)
        commands = self._mix(thrust, torque, est)
        return self._output(att if not isinstance(sp, RateSetpoint) else None, rates_sp, thrust, commands)

    def _outer_loop(self, est: Estimate) -> None:
        cmd = self.commander
        dt = self._outer_every * self._dt
        task = cmd.task
        descending = (task is not None and task.landing) or self._asked_down(est)
        self._descending = descending
        self._estimate_hover_thrust(est, dt)
        self.land_detector.update(est, self.status.thrust, cmd.armed, descending, dt)
        cmd.observe(est, self.land_detector.landed)
        task = cmd.task
        if not cmd.armed:
            self._traj_sp = self._att_sp = None
            return
        sp = cmd.offboard_setpoint if cmd.mode is FlightMode.OFFBOARD else None
        if cmd.mode is FlightMode.OFFBOARD:
            traj = sp if isinstance(sp, TrajectorySetpoint) else None
        else:
            traj = task.update(est, cmd.time_s) if task is not None else None
        self._traj_sp = traj
        takeoff = self.takeoff
        offboard = cmd.mode is FlightMode.OFFBOARD
        want = traj is not None and wants_takeoff(traj, est.position_ned_m[2], offboard)
        takeoff.update_state(cmd.armed, self.land_detector.landed, want, traj is None, cmd.time_s)
        self._ramping = takeoff.state is TakeoffState.RAMPUP
        if traj is not None:
            self._att_sp = self._position(self._limit_for_takeoff(traj, offboard, dt), est, dt)
        elif not isinstance(sp, AttitudeSetpoint | RateSetpoint | RotorSetpoint):
            self._att_sp = None

    def _limit_for_takeoff(self, traj: TrajectorySetpoint, offboard: bool, dt: float) -> TrajectorySetpoint:
        """The takeoff ramp's climb limit on the position loop (control.takeoff); during the ramp without the
        vertical acceleration feed-forward, as MulticopterPositionControl.cpp. The ramp rises to the climb limit
        of the setpoint's source: the auto modes' MPC_Z_V_AUTO_UP, or MPC_Z_VEL_MAX_UP in offboard."""
        p = self.params
        climb = p["MPC_Z_VEL_MAX_UP"] if offboard else min(p["MPC_Z_V_AUTO_UP"], p["MPC_Z_VEL_MAX_UP"])
        self.position_control.limit_for_takeoff(self.takeoff.update_ramp(dt, climb), self.takeoff.flying)
        if self._ramping and math.isfinite(traj.velocity_ned_m_s[2]):
            a = traj.acceleration_ned_m_s2
            return replace(traj, acceleration_ned_m_s2=(a[0], a[1], math.nan))
        return traj

    # -- the levels of the cascade, each a plug-in's when one is set (autopilot.plugins) ------------
    def _position(self, traj: TrajectorySetpoint, est: Estimate, dt: float) -> AttitudeSetpoint:
        pc = self.position_control
        if not self._plugged or ("position" not in self.plugins and "velocity" not in self.plugins):
            return pc.update(traj, est, dt)
        out = self.plugins.call("position", traj, est, dt) if "position" in self.plugins else None
        vsp = [float(v) for v in out] if out is not None else pc.velocity_setpoint(traj, est)
        if "velocity" in self.plugins:
            velocity_only = replace(traj, position_ned_m=(math.nan,) * 3, velocity_ned_m_s=tuple(vsp))
            att = self.plugins.call("velocity", velocity_only, est, dt)
            if att is not None:
                return att
        return pc.attitude_setpoint(vsp, traj, est, dt)

    def _attitude(self, att: AttitudeSetpoint, est: Estimate):
        if self._plugged and "attitude" in self.plugins:
            out = self.plugins.call("attitude", att, est, self._dt)
            if out is not None:
                return (float(out[0]), float(out[1]), float(out[2]))
        return self.attitude_control.update(est.quaternion, att.quaternion, att.yawspeed_ff_rad_s)

    def _rate(self, rates_sp, est: Estimate):
        if self._plugged and "rate" in self.plugins:
            out = self.plugins.call("rate", rates_sp, est, self._dt)
            if out is not None:
                return (float(out[0]), float(out[1]), float(out[2]))
        return self.rate_control.update(rates_sp, est.rates_frd_rad_s, self._dt, self.land_detector.on_ground,
                                        self.mixer.saturated)  # fmt: skip

    def _mix(self, thrust: float, torque, est: Estimate) -> list[float]:
        if self._plugged and "mixer" in self.plugins:
            out = self.plugins.call("mixer", (thrust, torque), est, self._dt, self.rotor_count)
            if out is not None:
                return [float(x) for x in out]
        return self.mixer.mix(thrust, torque)

    def _attitude_to_motors(self, att: AttitudeSetpoint, est: Estimate) -> list[float]:
        """Attitude, rate and mixer in one compiled call (control.inner_loop): the same laws as _attitude,
        _rate and _mix, for a tick no plug-in takes part in."""
        mixer = self.mixer
        rates_sp, c0, c1, c2, c3, rp_cut, yaw_cut = _attitude_to_motors(
            est.quaternion, est.rates_frd_rad_s, att.quaternion, float(att.yawspeed_ff_rad_s), att.thrust,
            self.land_detector.on_ground, mixer.saturated, *self._inner_loop_constants)  # fmt: skip
        mixer.saturated = (rp_cut, rp_cut, False)
        mixer.yaw_cut = yaw_cut
        return self._output(att, rates_sp, att.thrust, [c0, c1, c2, c3])

    def _estimate_hover_thrust(self, est: Estimate, dt: float) -> None:
        """Feed the hover thrust estimator in the air, and give its figure to the loops that use it."""
        hte = self.hover_thrust
        if self.commander.armed and not self.land_detector.on_ground and self._last_accel is not None:
            w, x, y, z = est.quaternion
            r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z
            f = self._last_accel
            acc_up = -(r20 * f[0] + r21 * f[1] + r22 * f[2]) - GRAVITY  # specific force to NED, then up
            hte.update(self.status.thrust * r22, acc_up, est.velocity_ned_m_s, dt)
        h = hte.hover_thrust
        self.position_control.hover_thrust = h
        self.land_detector.hover_thrust = h

    def _asked_down(self, est: Estimate) -> bool:
        """The last setpoint asks the vehicle down (or holds it at no more than hover thrust): in any mode,
        as PX4's land detector looks at the setpoint, not at the flight task (MulticopterLandDetector)."""
        traj = self._traj_sp
        if traj is not None:
            vz, z = traj.velocity_ned_m_s[2], traj.position_ned_m[2]
            if math.isfinite(vz) and vz > DESCEND_SP_M_S:
                return True
            return math.isfinite(z) and z > est.position_ned_m[2] + DESCEND_SP_BELOW_M
        sp = self.commander.offboard_setpoint if self.commander.mode is FlightMode.OFFBOARD else None
        return isinstance(sp, AttitudeSetpoint | RateSetpoint) and sp.thrust < self.hover_thrust.hover_thrust

    def _idle_on_ground(self) -> bool:
        cmd = self.commander
        if not self.land_detector.landed:
            return False
        flying_modes = (FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_MISSION, FlightMode.OFFBOARD)
        return cmd.mode not in flying_modes or (cmd.task is not None and cmd.task.landing) or self._descending

    def _reset_integrators(self) -> None:
        self.rate_control.reset()
        self.position_control.reset()

    def _output(self, att, rates_sp, thrust, commands) -> list[float]:
        if self._ramping:  # a thrust below idle still spins the rotors at idle, as PX4's output range starts there
            idle = self.params["MOT_SPIN_IDLE"]
            commands = [max(c, idle) for c in commands]
        self.status = ControlStatus(self._traj_sp, att, rates_sp, thrust, tuple(commands))
        return commands

    # -- convenience ----------------------------------------------------------------------
    def drain_events(self) -> list[Event]:
        events = list(self.commander.events)
        self.commander.events.clear()
        return events

    def set_offboard(self, sp: OffboardSetpoint) -> None:
        self.commander.set_offboard_setpoint(sp)

    @property
    def origin(self) -> GeodeticPoint | None:
        """Geodetic origin of the local frame (GPS_GLOBAL_ORIGIN), None before the first fixes."""
        return self.estimator.origin if self.estimator_name != "truth" else self._truth_origin

    def set_truth_origin(self, origin: GeodeticPoint) -> None:
        """The local frame's origin when the estimate is ground truth (the sim's home)."""
        self._truth_origin = origin
