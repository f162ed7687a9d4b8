"""The batched-tick ceiling: its compiled step is the vehicles' own laws to the bit, and its tick keeps them flying."""

import numpy as np
import pytest

from mavfleet.autopilot.control.inner_loop import attitude_to_motors
from mavfleet.autopilot.estimator.attitude import NO_MAG
from mavfleet.autopilot.estimator.pipeline import imu_step
from mavfleet.tools.bench.batched_ceiling import _to_arrays, ceiling_ticks, share_state, step_shared, today_ticks
from mavfleet.tools.bench.hover import hovering_fleet

ARRAYS = ("attitude", "position", "history", "rate")


@pytest.mark.slow
def test_the_batched_step_computes_each_vehicle_as_its_estimator_and_autopilot_do_to_the_last_bit() -> None:
    fleet, _, close = hovering_fleet(2, 240)
    try:
        vehicles = [v.vehicle for v in fleet]
        state = share_state(vehicles)
        aps = [v.autopilot for v in vehicles]
        _to_arrays(aps, state)
        state.imu[:] = np.array([v.sim._imu for v in vehicles]).reshape(-1, 6)
        before = {name: getattr(state, name).copy() for name in ARRAYS}
        dt, time_us = aps[0]._dt, vehicles[0].sim.time_us
        step_shared(state, dt, time_us)
        batched = {name: getattr(state, name).copy() for name in (*ARRAYS, "commands", "q", "rates")}
        for name in ARRAYS:  # the vehicles' own arrays are views of these rows: back to before the step
            getattr(state, name)[:] = before[name]
        for i, (v, ap) in enumerate(zip(vehicles, aps, strict=True)):
            a, est, sp = ap.estimator.attitude, ap.estimator, ap._att_sp
            (p, q, r), (x, y, z) = v.sim._imu
            q_est, rates = imu_step(a.q, a.rates, (p, q, r), (x, y, z), NO_MAG, False, dt, a.kinematic_acc_ned,
                                    time_us, True, True, *est._imu_step_constants)  # fmt: skip
            out = attitude_to_motors(q_est, rates, sp.quaternion, float(sp.yawspeed_ff_rad_s), sp.thrust,
                                     ap.land_detector.landed, ap.mixer.saturated,
                                     *ap._inner_loop_constants)  # fmt: skip
            assert list(out[1:5]) == batched["commands"][i].tolist()
            assert list(q_est) == batched["q"][i].tolist() and list(rates) == batched["rates"][i].tolist()
        for name in ARRAYS:
            assert np.array_equal(getattr(state, name), batched[name]), name
        assert not np.array_equal(before["rate"], batched["rate"])  # the step did move the state
    finally:
        close()


@pytest.mark.slow
def test_the_ceiling_tick_flies_the_vehicles_and_hands_them_back_to_todays_tick() -> None:
    fleet, poller, close = hovering_fleet(2, 244)
    try:
        state = share_state([v.vehicle for v in fleet])
        assert ceiling_ticks(fleet, poller, state, 250) > 0  # one second on the batched step
        assert today_ticks(fleet, poller, 250) > 0  # then one on today's, from where it left off
        for v in fleet:
            sv = v.vehicle
            assert v.flying
            assert abs(sv.truth_local()[2] + 5.0) < 0.3  # still hovering at 5 m
            assert np.allclose(sv.estimate.position_ned_m, sv.truth_local(), atol=0.5)
    finally:
        close()
