"""Position P and velocity PID: a trajectory setpoint to an attitude and collective thrust.

As PX4's PositionControl: position error gives a velocity setpoint (plus feed-forward),
limited to the speed limits; velocity error gives an acceleration (plus feed-forward); the
acceleration and gravity give a thrust vector, tilt-limited with vertical priority, whose
direction and the yaw setpoint give the attitude. The thrust is normalised through the hover
thrust (PX4's PositionControl::_accelerationControl: hover thrust gives 1 g), so the loop knows
no mass: `hover_thrust` is set by the autopilot from its hover thrust estimator.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.mathutil import Vec3, quat_from_body_z_yaw, yaw_from_quat
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import AttitudeSetpoint, TrajectorySetpoint

GRAVITY = 9.80665
# 0.6 m/s: a 4 m/s wind on the 0.5 kg quad_250 leaves 0.37 m/s of velocity error before the integrator
# has taken it (0.95 m/s^2 of drag over MPC_XY_VEL_P_ACC); at 0.3 m/s the integrator never started
XY_INTEGRATION_BAND_M_S = 0.6


class PositionController:
    def __init__(self, params: ParameterStore) -> None:
        self.hover_thrust = params["MPC_THR_HOVER"]  # normalised collective thrust that gives 1 g
        self.integral = [0.0, 0.0, 0.0]  # m/s^2
        self._prev_vel: Vec3 | None = None
        self.last_acceleration_sp: Vec3 = (0.0, 0.0, 0.0)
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
        self.acc_max_xy = p["MPC_ACC_HOR_MAX"]
        self.thr_min = p["MPC_THR_MIN"]
        self.thr_max = p["MPC_THR_MAX"]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self._prev_vel = None

    def update(self, sp: TrajectorySetpoint, est: Estimate, dt: float) -> AttitudeSetpoint:
        """Both loops: the trajectory setpoint to an attitude and collective thrust."""
        return self.attitude_setpoint(self.velocity_setpoint(sp, est), sp, est, dt)

    def velocity_setpoint(self, sp: TrajectorySetpoint, est: Estimate) -> list[float]:
        """The position loop: velocity setpoint (NED m/s) from the position error and the feed-forward,
        limited to MPC_XY_VEL_MAX horizontally and MPC_Z_VEL_MAX_UP/DN vertically."""
        pos = est.position_ned_m
        psp, vsp_ff = sp.position_ned_m, sp.velocity_ned_m_s
        vsp = [0.0, 0.0, 0.0]
        for i in range(3):
            ff = vsp_ff[i]
            v = 0.0 if ff != ff else ff
            if psp[i] == psp[i]:
                v += self.kp[i] * (psp[i] - pos[i])
            vsp[i] = v
        # speed limits: horizontal magnitude, then climb/descent
        h = math.hypot(vsp[0], vsp[1])
        if h > self.vel_max_xy:
            k = self.vel_max_xy / h
            vsp[0] *= k
            vsp[1] *= k
        vsp[2] = max(-self.vel_max_up, min(self.vel_max_dn, vsp[2]))
        return vsp

    def attitude_setpoint(self, vsp, sp: TrajectorySetpoint, est: Estimate, dt: float) -> AttitudeSetpoint:
        """The velocity loop: attitude and collective thrust for the velocity setpoint vsp (NED m/s), with
        the trajectory's acceleration feed-forward and yaw."""
        vel = est.velocity_ned_m_s
        asp_ff = sp.acceleration_ned_m_s2
        prev = self._prev_vel or vel
        self._prev_vel = vel
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            ff = asp_ff[i]
            d = (vel[i] - prev[i]) / dt if dt > 0 else 0.0
            acc[i] = self.kv[i] * (vsp[i] - vel[i]) + self.integral[i] - self.kd[i] * d + (0.0 if ff != ff else ff)

        if not est.position_valid:  # no horizontal aiding: fly level (PX4's Descend), never chase a drift
            acc[0] = acc[1] = 0.0
        a_xy = math.hypot(acc[0], acc[1])
        limited_xy = a_xy > self.acc_max_xy
        if limited_xy:
            acc[0] *= self.acc_max_xy / a_xy
            acc[1] *= self.acc_max_xy / a_xy
        thrust, saturated_xy, saturated_z = self._thrust_vector(acc)
        saturated_xy = saturated_xy or limited_xy
        # integrate unless the output is saturated in the direction the error pushes; horizontally
        # only near the setpoint, so transients (steps, trajectory lag) do not wind it up
        for i in range(3):
            err = vsp[i] - vel[i]
            if (saturated_xy and i < 2) or (saturated_z and i == 2 and err * self.integral[i] > 0):
                continue
            if i < 2 and (abs(err) > XY_INTEGRATION_BAND_M_S or not est.position_valid):
                continue
            self.integral[i] += self.ki[i] * err * dt
        self.integral[2] = max(-GRAVITY, min(GRAVITY, self.integral[2]))
        self.last_acceleration_sp = (acc[0], acc[1], acc[2])

        f_norm = math.sqrt(thrust[0] ** 2 + thrust[1] ** 2 + thrust[2] ** 2)
        z_b = (-thrust[0] / f_norm, -thrust[1] / f_norm, -thrust[2] / f_norm)
        yaw = sp.yaw_rad
        if yaw != yaw:
            yaw = yaw_from_quat(est.quaternion)
        yawspeed = sp.yawspeed_rad_s
        return AttitudeSetpoint(
            quat_from_body_z_yaw(z_b, yaw),
            f_norm,
            0.0 if yawspeed != yawspeed else yawspeed,
        )

    def _thrust_vector(self, acc: list[float]) -> tuple[Vec3, bool, bool]:
        """Normalised thrust (NED) for an acceleration setpoint, tilt- and thrust-limited, vertical first."""
        m = self.hover_thrust / GRAVITY  # normalised thrust per m/s^2
        fz = m * (acc[2] - GRAVITY)  # negative: upward thrust
        fz_min, fz_max = -self.thr_max, -self.thr_min
        saturated_z = not fz_min <= fz <= fz_max
        fz = max(fz_min, min(fz_max, fz))
        fx, fy = m * acc[0], m * acc[1]
        fxy = math.hypot(fx, fy)
        # tilt limit, and what thrust remains after the vertical component
        fxy_max = min(
            abs(fz) * math.tan(self.tilt_max),
            math.sqrt(max(0.0, self.thr_max**2 - fz * fz)),
        )
        saturated_xy = fxy > fxy_max
        if saturated_xy:
            k = fxy_max / fxy
            fx, fy = fx * k, fy * k
        return (fx, fy, fz), saturated_xy, saturated_z
