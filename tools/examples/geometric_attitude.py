"""An attitude plug-in: the geometric controller on SO(3) (Lee, Leok and McClamroch, 2010), as RotorPy has it.

    SimVehicle(plugins={"attitude": "mavfleet.tools.examples.geometric_attitude:GeometricAttitude"})
    mavfleet sitl --plugin attitude=mavfleet.tools.examples.geometric_attitude:GeometricAttitude

It replaces the built-in quaternion P controller (mavfleet.autopilot.plugins, level `attitude`):
the attitude error e_R = 1/2 vee(R_d^T R - R^T R_d) on the rotation matrices themselves, no Euler
angles and no quaternion sign to choose, gives the body rate setpoint -K e_R, plus the setpoint's yaw
rate feed-forward. R takes body FRD to NED. Gains in 1/s, from the vehicle's MC_ROLL_P, MC_PITCH_P
and MC_YAW_P.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.mathutil import rotate_inv
from mavfleet.autopilot.params import ParameterStore


def _matrix(q) -> list[list[float]]:
    w, x, y, z = q
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


class GeometricAttitude:
    def __init__(self, params: ParameterStore) -> None:
        self.k = (params["MC_ROLL_P"], params["MC_PITCH_P"], params["MC_YAW_P"])
        self.rate_max = math.radians(params["MC_ROLLRATE_MAX"])

    def update(self, setpoint, estimate, dt: float) -> tuple[float, float, float]:
        r, rd = _matrix(estimate.quaternion), _matrix(setpoint.quaternion)
        # E = R_d^T R - R^T R_d (skew-symmetric); e_R = 1/2 vee(E)
        e = [[sum(rd[k][i] * r[k][j] - r[k][i] * rd[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
        e_r = (0.5 * e[2][1], 0.5 * e[0][2], 0.5 * e[1][0])
        ff = rotate_inv(estimate.quaternion, (0.0, 0.0, setpoint.yawspeed_ff_rad_s))
        m = self.rate_max
        return tuple(max(-m, min(m, -self.k[i] * e_r[i] + ff[i])) for i in range(3))
