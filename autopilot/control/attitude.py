"""Quaternion attitude P controller (PX4's AttitudeControl): attitude error to body rates.

Roll and pitch are corrected first (reduced attitude), yaw with weight MC_YAW_WEIGHT.
The law is `attitude_rate_setpoint`, compiled (mavfleet.autopilot.jit): it runs every control tick.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.jit import jit_inline
from mavfleet.autopilot.mathutil import Quat, Vec3, body_z, clamp, quat_between, quat_conj, quat_mul, rotate_inv
from mavfleet.autopilot.params import ParameterStore


class AttitudeController:
    def __init__(self, params: ParameterStore) -> None:
        self.apply_params(params)

    def apply_params(self, p: ParameterStore) -> None:
        self.yaw_weight = float(p["MC_YAW_WEIGHT"])
        # the yaw weight shrinks the yaw error; PX4 compensates in the gain
        yaw_gain = p["MC_YAW_P"] / self.yaw_weight if self.yaw_weight > 1e-4 else 0.0
        self.gain = (float(p["MC_ROLL_P"]), float(p["MC_PITCH_P"]), float(yaw_gain))
        self.rate_max = tuple(math.radians(p[n]) for n in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"))

    def update(self, q: Quat, q_sp: Quat, yawspeed_ff: float = 0.0) -> Vec3:
        """Body rate setpoint (rad/s, FRD) from the attitude and its setpoint."""
        return attitude_rate_setpoint(q, q_sp, float(yawspeed_ff), self.gain, self.yaw_weight, self.rate_max)


@jit_inline
def attitude_rate_setpoint(q: Quat, q_sp: Quat, yawspeed_ff: float, gain: Vec3, yaw_weight: float,
                           rate_max: Vec3) -> Vec3:  # fmt: skip
    """Body rate setpoint (rad/s, FRD): the attitude error (q, q_sp: body FRD to NED) times the gains
    (1/s), roll and pitch first, yaw weighted; plus the yaw-rate feed-forward (rad/s about NED z),
    each axis clamped to rate_max (rad/s)."""
    e_z = body_z(q)
    e_z_d = body_z(q_sp)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1 - 1e-5 or abs(qd_red[2]) > 1 - 1e-5:
        qd_red = q_sp
    else:
        qd_red = quat_mul(qd_red, q)
    q_mix = quat_mul(quat_conj(qd_red), q_sp)
    if q_mix[0] < 0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    w = yaw_weight
    a0 = math.acos(clamp(q_mix[0], -1.0, 1.0))
    a3 = math.asin(clamp(q_mix[3], -1.0, 1.0))
    qd = quat_mul(qd_red, (math.cos(w * a0), 0.0, 0.0, math.sin(w * a3)))
    qe = quat_mul(quat_conj(q), qd)
    s = 2.0 if qe[0] >= 0 else -2.0
    r0, r1, r2 = s * qe[1] * gain[0], s * qe[2] * gain[1], s * qe[3] * gain[2]
    if yawspeed_ff != 0.0:
        # the feed-forward is about NED z; express it in body
        ff = rotate_inv(q, (0.0, 0.0, yawspeed_ff))
        r0, r1, r2 = r0 + ff[0], r1 + ff[1], r2 + ff[2]
    return (
        clamp(r0, -rate_max[0], rate_max[0]),
        clamp(r1, -rate_max[1], rate_max[1]),
        clamp(r2, -rate_max[2], rate_max[2]),
    )
