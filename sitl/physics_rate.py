"""The one rule for a physics rate (JSBSim steps per second): every caller that takes one checks it here.

A rate is valid when it is an integer multiple of the rate the vehicle is ticked at (the autopilot's
control rate, IMU_GYRO_RATEMAX, or a simulator port's sensor rate), at most MAX_PHYSICS_RATE_HZ, and
its period is a whole number of microseconds, the simulation clock's unit.
"""

from __future__ import annotations

from mavfleet.autopilot.params import ParameterStore

DEFAULT_PHYSICS_RATE_HZ = 1000  # four JSBSim steps a control period at the default 250 Hz
MAX_PHYSICS_RATE_HZ = 10_000
CONTROL_RATE_HZ = int(ParameterStore()["IMU_GYRO_RATEMAX"])  # the autopilot's default control rate


CONTROL_RATE = "the control rate, IMU_GYRO_RATEMAX"


def physics_rate_problem(
    rate_hz: object, tick_rate_hz: int = CONTROL_RATE_HZ, tick_name: str = CONTROL_RATE
) -> str | None:
    """What is wrong with a physics rate for a vehicle ticked at tick_rate_hz (named tick_name), or None."""
    valid = (
        isinstance(rate_hz, int)
        and not isinstance(rate_hz, bool)
        and tick_rate_hz <= rate_hz <= MAX_PHYSICS_RATE_HZ
        and rate_hz % tick_rate_hz == 0
        and 1_000_000 % rate_hz == 0
    )
    if valid:
        return None
    examples = [r for r in range(tick_rate_hz, MAX_PHYSICS_RATE_HZ + 1, tick_rate_hz) if 1_000_000 % r == 0][:4]
    rule = f"must be a multiple of {tick_name}={tick_rate_hz} Hz, up to {MAX_PHYSICS_RATE_HZ} Hz, with a period of"
    if not examples:
        return (
            f"{rule} whole microseconds, and no rate is: {tick_rate_hz} Hz itself has no period of whole microseconds"
        )
    return f"{rule} whole microseconds: {', '.join(map(str, examples))}, ..."


def check_physics_rate(
    rate_hz: object, tick_rate_hz: int = CONTROL_RATE_HZ, name: str = "physics_rate_hz", tick_name: str = CONTROL_RATE
) -> None:
    """Raise ValueError naming `name` and the value when the rate breaks the rule (physics_rate_problem)."""
    problem = physics_rate_problem(rate_hz, tick_rate_hz, tick_name)
    if problem:
        raise ValueError(f"{name} = {rate_hz!r}: {problem}")
