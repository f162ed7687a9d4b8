"""The compiled hover thrust step computes what its Python reads, to the bit, and the filter learns a hover
thrust that differs from MPC_THR_HOVER."""

import pytest

from mavfleet.autopilot.control.hover_thrust import HoverThrustEstimator
from mavfleet.autopilot.params import ParameterStore
from tests.autopilot.jit_cases import compiled_and_python

_CASES = """
import json, math, random
from mavfleet.autopilot.control.hover_thrust import HoverThrustEstimator
from mavfleet.autopilot.params import ParameterStore

rng = random.Random(11)
params = ParameterStore()
hte = HoverThrustEstimator(params)
out = []
for i in range(4000):
    u = rng.random()
    if u < 0.01:
        hte.reset()
    elif u < 0.02:  # another noise, gate or range: the constants follow the parameters
        params.set("HTE_ACC_GATE", rng.uniform(1.0, 10.0))
        params.set("HTE_THR_RANGE", rng.uniform(0.01, 0.4))
        hte.apply_params(params)
    thrust_up = rng.gauss(0.45, 0.1) if rng.random() > 0.02 else -0.1  # now and then none upwards
    acc_up = rng.gauss(0.0, 1.0) if rng.random() > 0.05 else rng.gauss(0.0, 40.0)  # bumps beyond the gate
    vel = (rng.gauss(0.0, 6.0), rng.gauss(0.0, 6.0), rng.gauss(0.0, 1.5))  # some too fast to fuse
    if rng.random() < 0.002:
        acc_up = math.nan
    hte.update(thrust_up, acc_up, vel, 0.02)
    out.append([x.hex() for x in hte._state.tolist()])
print(json.dumps(out))
"""


def test_the_compiled_hover_thrust_step_is_its_python_to_the_bit() -> None:
    compiled, python = compiled_and_python(_CASES)
    assert len(compiled) == 4000
    assert len({row[0] for row in compiled}) > 100  # the estimate moved: the cases fuse, not only gate
    assert compiled == python  # float.hex: every bit, NaN included


def test_the_filter_learns_a_heavier_vehicles_hover_thrust_and_gates_what_it_cannot_trust() -> None:
    """MPC_THR_HOVER 0.5 on a vehicle that hovers at 0.6: at thrust 0.5 it sinks (a_up = g 0.5/0.6 - g)."""
    hte = HoverThrustEstimator(ParameterStore())
    for k in range(1500):  # 30 s at 50 Hz, the measured acceleration alternating about the model's
        thrust = 0.5
        hte.update(thrust, 9.80665 * thrust / 0.6 - 9.80665 + (0.2 if k % 2 else -0.2), (0.0, 0.0, 0.0), 0.02)
    assert hte.estimate == pytest.approx(0.6, abs=0.01)
    learnt = hte.estimate
    hte.update(0.5, 0.0, (0.0, 0.0, 5.0), 0.02)  # too fast down to fuse
    hte.update(0.5, 0.0, (12.0, 0.0, 0.0), 0.02)  # too fast sideways
    hte.update(0.0, 0.0, (0.0, 0.0, 0.0), 0.02)  # no thrust up
    assert hte.estimate == learnt
