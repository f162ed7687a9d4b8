"""Position P and velocity PID: a trajectory setpoint to an attitude and collective thrust.

As PX4's PositionControl: position error gives a velocity setpoint (plus feed-forward),
limited to the speed limits; velocity error gives an acceleration (plus feed-forward); the
acceleration and gravity give a thrust vector, tilt-limited with vertical priority, whose
direction and the yaw setpoint give the attitude. The thrust is normalised through the hover
thrust (PX4's PositionControl::_accelerationControl: hover thrust gives 1 g), so the loop knows
no mass: `hover_thrust` is set by the autopilot from its hover thrust estimator.
The laws are `velocity_setpoint_ned` and `velocity_to_attitude`, compiled (mavfleet.autopilot.jit) and
called together as `position_to_attitude` once an outer-loop tick. On a cold cache a helper process compiles
it while the vehicle boots (control.outer_loop).
"""

from __future__ import annotations

import math

import numpy as np

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.jit import direct, jit, jit_inline, jittable
from mavfleet.autopilot.mathutil import GRAVITY, Vec3, hypot, norm3, quat_from_body_z_yaw, yaw_from_quat
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import AttitudeSetpoint, TrajectorySetpoint

# the band is wider than the velocity error a steady wind leaves on the lightest airframe before the
# integrator has taken it (the drag over MPC_XY_VEL_P_ACC), so that the integrator starts in wind
XY_INTEGRATION_BAND_M_S = 0.6


class PositionController:
    def __init__(self, params: ParameterStore) -> None:
        self.hover_thrust = params["MPC_THR_HOVER"]  # normalised collective thrust that gives 1 g
        self.integral = np.zeros(3)  # the velocity integrator (NED m/s^2), updated in place by the law
        self._prev_vel: Vec3 | None = None
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        self.kp = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        self.kv = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self.ki = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self.kd = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self.vel_max_xy = p["MPC_XY_VEL_MAX"]
        self.vel_max_up = p["MPC_Z_VEL_MAX_UP"]
        self.vel_max_dn = p["MPC_Z_VEL_MAX_DN"]
        self.tilt_max = math.radians(p["MPC_TILTMAX_AIR"])
        self.tilt_max_takeoff = math.radians(p["MPC_TILTMAX_LND"])
        self.acc_max_xy = p["MPC_ACC_HOR_MAX"]
        self.thr_min = p["MPC_THR_MIN"]
        self.thr_max = p["MPC_THR_MAX"]
        # the laws' arguments that only parameters change, as velocity_setpoint_ned and velocity_to_attitude
        # take them (the tilt limit as its tangent, the thrust limit also squared)
        self._limits = (self.kp, self.vel_max_xy, self.vel_max_up, self.vel_max_dn)
        self._gains = (self.kv, self.ki, self.kd, self.acc_max_xy, self.thr_min, self.thr_max, self.thr_max**2,
                       math.tan(self.tilt_max))  # fmt: skip
        self._takeoff: tuple[float, bool] | None = None  # the limits limit_for_takeoff last set

    def limit_for_takeoff(self, climb_m_s: float, flying: bool) -> None:
        """The takeoff's limits (control.takeoff), as MulticopterPositionControl.cpp sets them: the climb-speed
        limit climb_m_s (m/s up, at most MPC_Z_VEL_MAX_UP; negative during the ramp's start) and, until the ramp
        has ended (not flying), a thrust floor of zero and MPC_TILTMAX_LND's tilt."""
        if self._takeoff == (climb_m_s, flying):
            return
        self._takeoff = (climb_m_s, flying)
        self._limits = (self.kp, self.vel_max_xy, min(climb_m_s, self.vel_max_up), self.vel_max_dn)
        thr_min, tilt = (self.thr_min, self.tilt_max) if flying else (0.0, self.tilt_max_takeoff)
        self._gains = (self.kv, self.ki, self.kd, self.acc_max_xy, thr_min, self.thr_max, self.thr_max**2,
                       math.tan(tilt))  # fmt: skip

    def reset(self) -> None:
        self.integral[:] = 0.0
        self._prev_vel = None

    def update(self, sp: TrajectorySetpoint, est: Estimate, dt: float) -> AttitudeSetpoint:
        """Both loops: the trajectory setpoint to an attitude and collective thrust, in one compiled call."""
        vel = est.velocity_ned_m_s
        q, thrust, yawspeed = _position_to_attitude(
            est.position_ned_m, vel, self._previous_velocity(vel), est.quaternion, est.position_valid,
            sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2, sp.yaw_rad, sp.yawspeed_rad_s, dt,
            self.hover_thrust, self.integral, *self._limits, *self._gains)  # fmt: skip
        return AttitudeSetpoint(q, thrust, yawspeed)

    def velocity_setpoint(self, sp: TrajectorySetpoint, est: Estimate) -> Vec3:
        """The position loop alone: the velocity setpoint (NED m/s)."""
        return velocity_setpoint_ned(est.position_ned_m, sp.position_ned_m, sp.velocity_ned_m_s, *self._limits)

    def attitude_setpoint(self, vsp, sp: TrajectorySetpoint, est: Estimate, dt: float) -> AttitudeSetpoint:
        """The velocity loop alone: attitude and collective thrust for the velocity setpoint vsp (NED m/s), with
        the trajectory's acceleration feed-forward and yaw."""
        vel = est.velocity_ned_m_s
        q, thrust, yawspeed = velocity_to_attitude(
            (float(vsp[0]), float(vsp[1]), float(vsp[2])), vel, self._previous_velocity(vel), est.quaternion,
            est.position_valid, sp.acceleration_ned_m_s2, sp.yaw_rad, sp.yawspeed_rad_s, dt, self.hover_thrust,
            self.integral, *self._gains)  # fmt: skip
        return AttitudeSetpoint(q, thrust, yawspeed)

    def _previous_velocity(self, vel: Vec3) -> Vec3:
        """The last tick's velocity (NED m/s) for the D term, vel itself on the first tick; vel is kept."""
        prev = self._prev_vel or vel
        self._prev_vel = vel
        return prev


@jit
def position_to_attitude(pos, vel, prev_vel, q, position_valid, pos_sp, vel_ff, acc_ff, yaw_sp, yawspeed_sp, dt,
                         hover_thrust, integral, kp, vel_max_xy, vel_max_up, vel_max_dn, kv, ki, kd, acc_max_xy,
                         thr_min, thr_max, thr_max_sq, tan_tilt_max):  # fmt: skip
    """velocity_setpoint_ned, then velocity_to_attitude on its output: the attitude setpoint (body FRD to
    NED), collective thrust (0..1) and yaw rate (rad/s) for a trajectory setpoint, in one compiled call."""
    vsp = velocity_setpoint_ned(pos, pos_sp, vel_ff, kp, vel_max_xy, vel_max_up, vel_max_dn)
    return velocity_to_attitude(vsp, vel, prev_vel, q, position_valid, acc_ff, yaw_sp, yawspeed_sp, dt,
                                hover_thrust, integral, kv, ki, kd, acc_max_xy, thr_min, thr_max, thr_max_sq,
                                tan_tilt_max)  # fmt: skip


_position_to_attitude = direct(position_to_attitude)


def compile_for_flight() -> None:
    """Compile position_to_attitude for the argument types PositionController.update passes in flight
    (control.outer_loop)."""
    est = Estimate(0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, True)
    PositionController(ParameterStore()).update(TrajectorySetpoint.hold((0.0, 0.0, -2.0), 0.0), est, 0.02)


@jit_inline
def velocity_setpoint_ned(pos, pos_sp, vel_ff, kp, vel_max_xy, vel_max_up, vel_max_dn):
    """The position loop: velocity setpoint (NED m/s) from the position error (pos_sp - pos, NED m, a NaN
    axis free) times kp (1/s) plus the feed-forward vel_ff (NED m/s, NaN: none), limited to vel_max_xy
    horizontally and to vel_max_up / vel_max_dn vertically (m/s)."""
    vx = _axis_velocity(pos[0], pos_sp[0], vel_ff[0], kp[0])
    vy = _axis_velocity(pos[1], pos_sp[1], vel_ff[1], kp[1])
    vz = _axis_velocity(pos[2], pos_sp[2], vel_ff[2], kp[2])
    # speed limits: horizontal magnitude, then climb/descent
    h = hypot(vx, vy)
    if h > vel_max_xy:
        k = vel_max_xy / h
        vx *= k
        vy *= k
    return (vx, vy, max(-vel_max_up, min(vel_max_dn, vz)))


@jittable
def _axis_velocity(p: float, p_sp: float, v_ff: float, kp: float) -> float:
    v = 0.0 if v_ff != v_ff else v_ff
    if p_sp == p_sp:
        v += kp * (p_sp - p)
    return v


@jit_inline
def velocity_to_attitude(vsp, vel, prev_vel, q, position_valid, acc_ff, yaw_sp, yawspeed_sp, dt, hover_thrust,
                         integral, kv, ki, kd, acc_max_xy, thr_min, thr_max, thr_max_sq, tan_tilt_max):  # fmt: skip
    """The velocity loop: the attitude setpoint (body FRD to NED), collective thrust (0..1) and yaw rate (rad/s)
    for the velocity setpoint vsp (NED m/s), from the velocity vel and the last tick's prev_vel (NED m/s), with
    the acceleration feed-forward acc_ff (NED m/s^2, NaN: none) and the yaw setpoint yaw_sp (rad, NaN: hold
    the heading of q) and yawspeed_sp (rad/s, NaN: none); dt: the loop's period (s). integral (NED m/s^2)
    is updated in place. After it, the gains (kv, ki, kd) and limits as PositionController.apply_params
    gives them."""
    ax = _axis_acceleration(vsp[0], vel[0], prev_vel[0], acc_ff[0], integral[0], kv[0], kd[0], dt)
    ay = _axis_acceleration(vsp[1], vel[1], prev_vel[1], acc_ff[1], integral[1], kv[1], kd[1], dt)
    az = _axis_acceleration(vsp[2], vel[2], prev_vel[2], acc_ff[2], integral[2], kv[2], kd[2], dt)
    if not position_valid:  # no horizontal aiding: fly level (PX4's Descend), never chase a drift
        ax = ay = 0.0
    a_xy = hypot(ax, ay)
    limited_xy = a_xy > acc_max_xy
    if limited_xy:
        ax *= acc_max_xy / a_xy
        ay *= acc_max_xy / a_xy
    thrust, saturated_xy, saturated_z = thrust_vector(ax, ay, az, hover_thrust, thr_min, thr_max, thr_max_sq,
                                                      tan_tilt_max)  # fmt: skip
    saturated_xy = saturated_xy or limited_xy
    # integrate unless the output is saturated in the direction the error pushes; horizontally
    # only near the setpoint, so transients (steps, trajectory lag) do not wind it up
    horizontal = not saturated_xy and position_valid
    err = vsp[0] - vel[0]
    if horizontal and not abs(err) > XY_INTEGRATION_BAND_M_S:
        integral[0] += ki[0] * err * dt
    err = vsp[1] - vel[1]
    if horizontal and not abs(err) > XY_INTEGRATION_BAND_M_S:
        integral[1] += ki[1] * err * dt
    err = vsp[2] - vel[2]
    if not (saturated_z and err * integral[2] > 0):
        integral[2] += ki[2] * err * dt
    integral[2] = max(-GRAVITY, min(GRAVITY, integral[2]))

    f_norm = norm3(thrust)
    if f_norm > 1e-9:
        z_b = (-thrust[0] / f_norm, -thrust[1] / f_norm, -thrust[2] / f_norm)
    else:  # no thrust (the takeoff ramp's start): keep level, as PX4's bodyzToAttitude
        z_b = (0.0, 0.0, 1.0)
    yaw = yaw_sp
    if yaw != yaw:
        yaw = yaw_from_quat(q)
    return quat_from_body_z_yaw(z_b, yaw), f_norm, 0.0 if yawspeed_sp != yawspeed_sp else yawspeed_sp


@jittable
def _axis_acceleration(v_sp, v, v_prev, a_ff, integral, kv, kd, dt):
    """One axis of the velocity PID: P on the error, the integral, D on the measured velocity (m/s^2)."""
    d = (v - v_prev) / dt if dt > 0 else 0.0
    return kv * (v_sp - v) + integral - kd * d + (0.0 if a_ff != a_ff else a_ff)


@jittable
def thrust_vector(ax, ay, az, hover_thrust, thr_min, thr_max, thr_max_sq, tan_tilt_max):
    """Normalised thrust (NED) for an acceleration setpoint (NED m/s^2), tilt- and thrust-limited, vertical
    first; and whether it was cut horizontally and vertically."""
    m = hover_thrust / GRAVITY  # normalised thrust per m/s^2
    fz = m * (az - GRAVITY)  # negative: upward thrust
    fz_min, fz_max = -thr_max, -thr_min
    saturated_z = not fz_min <= fz <= fz_max
    fz = max(fz_min, min(fz_max, fz))
    fx, fy = m * ax, m * ay
    fxy = hypot(fx, fy)
    # tilt limit, and what thrust remains after the vertical component
    fxy_max = min(abs(fz) * tan_tilt_max, math.sqrt(max(0.0, thr_max_sq - fz * fz)))
    saturated_xy = fxy > fxy_max
    if saturated_xy:
        k = fxy_max / fxy
        fx, fy = fx * k, fy * k
    return (fx, fy, fz), saturated_xy, saturated_z
