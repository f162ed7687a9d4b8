"""jit.direct: the control loops' compiled calls skip numba's argument typing once compiled, and calls with
arguments of other types still get a compiled function of their own, as through numba's dispatcher."""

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
