"""Why arming is unsafe now: the pre-arm checks the commander runs, with the reasons PX4's words give."""

from __future__ import annotations

import math

from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.params import ParameterStore


def preflight_failures(est: Estimate | None, landed: bool, params: ParameterStore) -> list[str]:
    """Reasons arming is unsafe now (empty when it is safe): estimates not ready, not level, not landed."""
    out = []
    if est is None or not est.attitude_valid:
        out.append("attitude estimate not ready")
    if est is None or not est.position_valid:
        out.append("position estimate not ready (waiting for GPS)")
    return out + attitude_and_landing_failures(est, landed, params)


def attitude_and_landing_failures(est: Estimate | None, landed: bool, params: ParameterStore) -> list[str]:
    """The preflight checks on the vehicle's attitude and land state: not level, not landed."""
    out = []
    if est is not None and est.attitude_valid:
        w, x, y, _z = est.quaternion
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))
        if tilt > params["COM_ARM_TILT_MAX"]:
            out.append(f"vehicle not level (tilt {tilt:.0f} deg > COM_ARM_TILT_MAX)")
    if not landed:
        out.append("vehicle not landed")
    return out
