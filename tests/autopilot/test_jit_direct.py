"""jit.direct: the control loops' compiled calls skip numba's argument typing once compiled, and calls with
arguments of other types still get a compiled function of their own, as through numba's dispatcher."""

import subprocess
import sys

import numba
import numpy as np
import pytest

from mavfleet.autopilot.jit import direct
from mavfleet.autopilot.mathutil import clamp


def _jitted_sum():
    @numba.njit
    def total(t, x, a):
        return t[0] + t[1] + x + a[0]

    return total


def test_direct_calls_the_compiled_code_once_the_function_has_one_signature() -> None:
    total = _jitted_sum()
    call = direct(total)
    a = np.ones(1)
    assert call((1.0, 2.0), 0.5, a) == 4.5  # the first call compiles, through the dispatcher
    assert len(total.overloads) == 1
    # past the dispatcher an int unboxes as the float of the one signature; the dispatcher would compile anew
    assert call((1.0, 2.0), 3, a) == 7.0
    assert len(total.overloads) == 1
    assert total((1.0, 2.0), 3, a) == 7.0
    assert len(total.overloads) == 2


@pytest.mark.filterwarnings("ignore::numba.NumbaPendingDeprecationWarning")  # the list, reflected
def test_arguments_that_do_not_unbox_go_through_the_dispatcher_which_compiles_for_them() -> None:
    total = _jitted_sum()
    call = direct(total)
    a = np.ones(1)
    assert call((1.0, 2.0), 0.5, a) == 4.5
    assert call((1.0, 2.0), 0.5, a) == 4.5
    # a list is no tuple and a 3-tuple not the 2-tuple compiled: each fails to unbox, before any code runs
    assert call([1.0, 2.0], 0.5, a) == 4.5
    assert call((1.0, 2.0, 9.0), 0.5, a) == 4.5
    assert len(total.overloads) == 3
    assert call((1.0, 2.0), 0.25, a) == 4.25  # on through the dispatcher, which holds all three


def test_a_type_error_of_the_dispatcher_itself_is_raised() -> None:
    total = _jitted_sum()
    call = direct(total)
    with pytest.raises(TypeError):
        call((1.0, 2.0), 0.5)  # one argument short, before anything was compiled


def test_plain_python_is_called_as_it_is() -> None:
    call = direct(clamp)  # a jittable helper: plain Python for Python callers
    assert call(5.0, 0.0, 1.0) == 1.0
    assert call(-1, 0, 1) == 0


def test_a_float_where_the_signature_has_an_int_is_never_truncated() -> None:
    @numba.njit
    def total(t, x):
        return t[0] + t[1] + x

    call = direct(total)
    assert call((1.0, 2.0), 1) == 4.0  # compiled with an int x
    assert call((1.0, 2.0), 2) == 5.0
    assert call((1.5, 2.5), 0.25) == 4.25  # past the dispatcher, 0.25 would have been taken as 0
    assert call((1.5, 2.5), 0.5) == 4.5


def test_a_signature_with_ints_in_a_tuple_is_called_through_the_dispatcher() -> None:
    @numba.njit
    def total(t, x):
        return t[0] + t[1] + x

    call = direct(total)
    assert call((1, 2), 1.0) == 4.0  # the first setpoint of a script, in ints
    assert call((1.5, 2.5), 0.25) == 4.25
    assert call((1, 2), 1.0) == 4.0


_FLY_AND_REPORT = """
from mavfleet.autopilot import autopilot
from mavfleet.autopilot.estimator import pipeline
from mavfleet.autopilot.modes import FlightMode
from mavfleet.sitl.vehicle import SimVehicle

def pinned(call):
    cells = dict(zip(call.__code__.co_freevars, (c.cell_contents for c in call.__closure__), strict=True))
    return cells["entry"] is not None

v = SimVehicle()
v.run(3.0)
v.arm()
v.takeoff(3.0)
v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=30.0)  # after PX4's spool-up and ramp
print(v.truth.position_ned_m[2] < -2.0, pinned(pipeline._imu_step), pinned(autopilot._attitude_to_motors))
"""


def test_a_flying_vehicles_compiled_calls_go_past_the_dispatcher() -> None:
    """The arguments the estimator and the cascade pass keep one signature in flight, with no int in a tuple:
    else every tick would pay the dispatcher again. In a process of its own: the first call decides."""
    out = subprocess.run([sys.executable, "-c", _FLY_AND_REPORT], capture_output=True, text=True, check=True)
    flying, estimator, cascade = out.stdout.split()
    assert flying == "True"
    assert estimator == "True"
    assert cascade == "True"
