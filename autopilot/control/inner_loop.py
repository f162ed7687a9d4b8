"""The control-rate cascade below the attitude setpoint in one compiled call: attitude -> rate -> mixer.

The three laws are those of control.attitude, control.rate and control.mixer, called in the same order
with the same numbers; composed here so that a tick pays one call into compiled code, not three.
"""

from __future__ import annotations

from mavfleet.autopilot.control.attitude import attitude_rate_setpoint
from mavfleet.autopilot.control.mixer import allocate
from mavfleet.autopilot.control.rate import rate_torque
from mavfleet.autopilot.jit import jit


@jit
def attitude_to_motors(q, rates, q_sp, yawspeed_ff, thrust, freeze_integral, saturated, dt, att_gain, yaw_weight,
                       rate_max, rate_state, rate_gains, mix, thrust_model):  # fmt: skip
    """The body-rate setpoint (rad/s, FRD), the four motor outputs (0..1) and whether roll/pitch and yaw
    were cut, for the attitude q and rates (estimate) and the setpoint q_sp (body FRD to NED), yawspeed_ff
    (rad/s) and thrust (0..1); freeze_integral and saturated as rate_torque takes them, then the period (s)
    and what only parameters change (AttitudeController's, RateController's and Mixer's)."""
    rates_sp = attitude_rate_setpoint(q, q_sp, yawspeed_ff, att_gain, yaw_weight, rate_max)
    torque = rate_torque(rate_state, rate_gains, rates_sp, rates, dt, freeze_integral, saturated)
    c0, c1, c2, c3, rp_cut, yaw_cut = allocate(mix, thrust_model, thrust, torque)
    return rates_sp, c0, c1, c2, c3, rp_cut, yaw_cut
