"""The outer loop's compiled laws, compiled ahead of the flight.

On a cold cache a helper process (jit.compile_ahead, started by the autopilot as it boots) compiles the position
loop (position.position_to_attitude) and the hover thrust estimator's step (hover_thrust.hover_thrust_step) on
the other core, while the vehicle compiles its estimator and attitude loops itself: in the process they added
0.8-0.9 s and 0.36 s to a cold `mavfleet run paper`, whose compile the performance issue allows 2 s.
"""

from __future__ import annotations

from mavfleet.autopilot.control import hover_thrust, position

WARM_UP = "mavfleet.autopilot.control.outer_loop:compile_for_flight"  # what the helper runs


def compile_for_flight() -> None:
    """Compile the outer loop's laws for the argument types of a flight: the position loop first, which a vehicle
    calls at its first outer-loop tick, then the hover thrust step, which it calls once in the air."""
    position.compile_for_flight()
    hover_thrust.compile_for_flight()
