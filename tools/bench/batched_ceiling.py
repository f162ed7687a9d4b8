"""Benchmark: the most a struct-of-arrays control tick could take off a fleet worker's vehicle-tick.

    python -m mavfleet.tools.bench.batched_ceiling [--vehicles 64] [--pairs 10]

The performance issue proposes to step the control-rate parts of all a worker's vehicles as one compiled
call over their state kept in arrays: the IMU sample, the estimator's IMU step, and attitude, rate and
mixer. This measures the most that could give, before anyone builds it, on vehicles really flying.

It builds --vehicles hovering vehicles as tools.bench.tick does, then moves each one's estimator and rate
controller state into rows of shared arrays (share_state: views, so the vehicle's own code runs on them
unchanged). Then it alternates blocks of two kinds of tick, --pairs times each:

- today's: one poll, then sitl.mavlink_vehicle.tick_all;
- the ceiling (ceiling_ticks): one poll; the Python a batched tick would have to keep, and no more (the
  barometer, magnetometer and GPS samples when they are due, the barometer and GPS fusion, and the 50 Hz loop
  with its estimate and the setpoint it writes into the arrays); one compiled call (step_all) for every
  vehicle's IMU step and inner loop, made of the estimator's mahony_step and predict_into and
  control.inner_loop's attitude_to_motors; then the physics and the endpoint as today.

The ceiling leaves out what a redesign would still pay: the IMU noise (its samples are the physics' averages),
each tick's checks (armed, landed, the offboard level, plug-ins, injected failures, a non-finite estimate),
the estimator's bookkeeping (sample intervals, the GPS timeout, the tilt hand-over), a second compiled call
so that the 50 Hz loop runs between the estimate and the inner loop as it does today, and the estimate handed
to the endpoint on every tick. So it is an upper bound on the gain. It prints both ticks' medians and their
paired ratio, and checks the ceiling against the tick benchmark's target: exit 1 if even the ceiling misses it,
i.e. that redesign alone cannot meet the target on this host now.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass

import numpy as np

from mavfleet.autopilot.control.inner_loop import attitude_to_motors
from mavfleet.autopilot.control.rate import INTEGRAL
from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.estimator.attitude import mahony_step
from mavfleet.autopilot.estimator.position import B, P, V, predict_into
from mavfleet.autopilot.jit import jit
from mavfleet.tools.bench.hover import hovering_fleet, run
from mavfleet.tools.bench.tick import TARGET_US

FIRST_INSTANCE = 150
TICKS_PER_BLOCK = 100


@dataclass
class SharedState:
    """A worker's vehicles' control-rate state, one row a vehicle (body FRD, NED, SI as the estimator's and the
    controllers' own): what step_all reads and writes."""

    imu: np.ndarray  # (n, 6) body rates (rad/s) and specific force (m/s^2), the physics' averages over the period
    mag: np.ndarray  # (n, 3) the magnetometer sample (gauss) where has_mag
    has_mag: np.ndarray  # (n,) bool
    q: np.ndarray  # (n, 4) the attitude estimate, body FRD to NED
    rates: np.ndarray  # (n, 3) bias-corrected body rates (rad/s)
    kinematic_acc: np.ndarray  # (n, 3) the vehicle's own acceleration (NED, m/s^2) the attitude filter removes
    attitude: np.ndarray  # (n, 7) AttitudeEstimator.state
    attitude_gains: np.ndarray  # (n, 4) kp_acc, kp_mag, ki, declination_rad
    position: np.ndarray  # (n, 11) PositionEstimator.state
    history: np.ndarray  # (n, HISTORY, 7) PositionEstimator.history
    q_sp: np.ndarray  # (n, 4) the attitude setpoint
    setpoint: np.ndarray  # (n, 2) its yaw rate feed-forward (rad/s) and thrust (0..1)
    landed: np.ndarray  # (n,) bool: the land detector's, which freezes the rate integrator
    cut: np.ndarray  # (n,) bool: the mixer cut roll and pitch last tick (the rate loop's anti-windup)
    attitude_gain: np.ndarray  # (n, 3) AttitudeController.gain
    yaw_weight: np.ndarray  # (n,)
    rate_max: np.ndarray  # (n, 3) rad/s
    rate: np.ndarray  # (n, 13) RateController.state
    rate_gains: np.ndarray  # (n, 16) RateController's gains
    mix: np.ndarray  # (n, 4, 4) the allocation
    thrust_model: np.ndarray  # (n,) THR_MDL_FAC
    commands: np.ndarray  # (n, 4) the rotor commands out (0..1)


@jit
def step_all(s_imu, s_mag, s_has_mag, dt, time_us, s_q, s_rates, s_kin, s_att, s_att_gains, s_pos, s_history, s_q_sp,
             s_sp, s_landed, s_cut, s_att_gain, s_yaw_weight, s_rate_max, s_rate, s_rate_gains, s_mix, s_thrust_model,
             s_commands):  # fmt: skip
    """Every vehicle's IMU step (mahony_step, then predict_into) and inner loop (attitude_to_motors) for one
    control period dt (s) at time_us, on SharedState's arrays in its order, called with the same types as
    Estimator and Autopilot call them, so each row comes out as the vehicle's own code would compute it."""
    for i in range(s_imu.shape[0]):
        gyro = (s_imu[i, 0], s_imu[i, 1], s_imu[i, 2])
        accel = (s_imu[i, 3], s_imu[i, 4], s_imu[i, 5])
        q, rates = mahony_step(s_att[i], (s_q[i, 0], s_q[i, 1], s_q[i, 2], s_q[i, 3]), gyro, accel,
                               (s_mag[i, 0], s_mag[i, 1], s_mag[i, 2]), s_has_mag[i], dt,
                               (s_kin[i, 0], s_kin[i, 1], s_kin[i, 2]), s_att_gains[i, 0], s_att_gains[i, 1],
                               s_att_gains[i, 2], s_att_gains[i, 3])  # fmt: skip
        predict_into(s_pos[i], s_history[i], time_us, q, accel, dt)
        _, c0, c1, c2, c3, cut, _ = attitude_to_motors(
            q, rates, (s_q_sp[i, 0], s_q_sp[i, 1], s_q_sp[i, 2], s_q_sp[i, 3]), s_sp[i, 0], s_sp[i, 1], s_landed[i],
            (s_cut[i], s_cut[i], False), dt, (s_att_gain[i, 0], s_att_gain[i, 1], s_att_gain[i, 2]), s_yaw_weight[i],
            (s_rate_max[i, 0], s_rate_max[i, 1], s_rate_max[i, 2]), s_rate[i], s_rate_gains[i], s_mix[i],
            s_thrust_model[i])  # fmt: skip
        for k in range(4):
            s_q[i, k] = q[k]
        for k in range(3):
            s_rates[i, k] = rates[k]
        s_commands[i, 0], s_commands[i, 1], s_commands[i, 2], s_commands[i, 3] = c0, c1, c2, c3
        s_cut[i] = cut


def step_shared(state: SharedState, dt: float, time_us: int) -> None:
    """step_all on a SharedState's arrays: every vehicle's IMU step and inner loop for one period dt (s) at time_us."""
    step_all(state.imu, state.mag, state.has_mag, dt, time_us, state.q, state.rates, state.kinematic_acc,
             state.attitude, state.attitude_gains, state.position, state.history, state.q_sp, state.setpoint,
             state.landed, state.cut, state.attitude_gain, state.yaw_weight, state.rate_max, state.rate,
             state.rate_gains, state.mix, state.thrust_model, state.commands)  # fmt: skip


def share_state(vehicles: list) -> SharedState:
    """SharedState of these flying SimVehicles, their estimator and rate controller state moved into its rows: each
    vehicle's arrays become views of its row, so today's tick and the ceiling's run on the same state."""
    aps = [v.autopilot for v in vehicles]
    atts = [ap.estimator.attitude for ap in aps]
    poss = [ap.estimator.position for ap in aps]
    if not all(a.initialized for a in atts) or not all(p.valid for p in poss):
        raise RuntimeError("the ceiling needs vehicles whose estimators run (initialised, position valid)")
    n = len(vehicles)
    constants = [ap._inner_loop_arguments() for ap in aps]  # dt, gain, yaw_weight, rate_max, state, gains, mix, model
    state = SharedState(
        imu=np.zeros((n, 6)),
        mag=np.zeros((n, 3)),
        has_mag=np.zeros(n, dtype=np.bool_),
        q=np.zeros((n, 4)),
        rates=np.zeros((n, 3)),
        kinematic_acc=np.zeros((n, 3)),
        attitude=np.array([a.state for a in atts]),
        attitude_gains=np.array([(a.kp_acc, a.kp_mag, a.ki, a.declination_rad) for a in atts]),
        position=np.array([p.state for p in poss]),
        history=np.array([p.history for p in poss]),
        q_sp=np.zeros((n, 4)),
        setpoint=np.zeros((n, 2)),
        landed=np.zeros(n, dtype=np.bool_),
        cut=np.zeros(n, dtype=np.bool_),
        attitude_gain=np.array([c[1] for c in constants]),
        yaw_weight=np.array([c[2] for c in constants]),
        rate_max=np.array([c[3] for c in constants]),
        rate=np.array([c[4] for c in constants]),
        rate_gains=np.array([c[5] for c in constants]),
        mix=np.array([c[6] for c in constants]),
        thrust_model=np.array([c[7] for c in constants]),
        commands=np.zeros((n, 4)),
    )
    for i, (ap, a, p) in enumerate(zip(aps, atts, poss, strict=True)):
        a.state = state.attitude[i]
        p.state, p.history = state.position[i], state.history[i]
        p.p, p.v, p.b = p.state[P], p.state[V], p.state[B]
        ap.estimator._imu_step_constants = (a.state, a.kp_acc, a.kp_mag, a.ki, a.declination_rad, p.state, p.history)
        ap.rate_control.state = state.rate[i]
        ap.rate_control.integral = state.rate[i][INTEGRAL]
        ap._inner_loop_constants = ap._inner_loop_arguments()
    return state


def ceiling_ticks(fleet: list, poller, state: SharedState, ticks: int) -> float:
    """Step the MavlinkVehicles `ticks` control periods as a batched tick would at best (the module's docstring);
    microseconds per vehicle-tick. Each vehicle's scalar state is handed to the arrays before and back after,
    so today's tick goes on from where this one left off."""
    vehicles = [v.vehicle for v in fleet]
    sims = [v.sim for v in vehicles]
    aps = [v.autopilot for v in vehicles]
    _to_arrays(aps, state)
    dt = aps[0]._dt
    period_us = round(dt * 1e6)
    t0 = time.perf_counter_ns()
    for _ in range(ticks):
        poller.poll()
        time_us = sims[0].time_us  # a worker's vehicles step together
        for i, (sim, ap) in enumerate(zip(sims, aps, strict=True)):
            if _slow_sensor_due(sim._sensors, time_us):
                _fuse_slow(sim.sensors(), ap.estimator, state, i)
        state.imu[:] = np.array([sim._imu for sim in sims]).reshape(-1, 6)
        step_shared(state, dt, time_us)
        state.has_mag[:] = False
        commands = state.commands.tolist()
        for i, (vehicle, ap) in enumerate(zip(vehicles, aps, strict=True)):
            vehicle._commands = commands[i]
            if ap._tick % ap._outer_every == 0:
                _outer_loop(ap, state, i, time_us)
            ap._tick += 1
        for vehicle in vehicles:
            vehicle.step_physics()
        for v in fleet:
            v.end_tick()
    spent = (time.perf_counter_ns() - t0) / ticks / len(fleet) / 1000
    _from_arrays(aps, sims, state, period_us)
    return spent


def _slow_sensor_due(sensors, time_us: int) -> bool:
    return (time_us >= sensors._next_baro_us or time_us >= sensors._next_mag_us or time_us >= sensors._next_gps_us
            or time_us >= sensors._gps_out_us)  # fmt: skip


def _fuse_slow(frame, estimator, state: SharedState, i: int) -> None:
    """The barometer and GPS fusion of Estimator.update at their nominal intervals, and the magnetometer sample
    for step_all: the Python a batched tick keeps for the slow sensors."""
    position = estimator.position
    if frame.mag is not None:
        state.mag[i] = frame.mag.field_gauss
        state.has_mag[i] = True
    if frame.baro is not None:
        position.fuse_baro(frame.baro, 0.02)
    if frame.gps is not None:
        position.fuse_gps(frame.gps, 0.1)
        state.kinematic_acc[i] = position.kinematic_acc


def _outer_loop(ap, state: SharedState, i: int, time_us: int) -> None:
    """The 50 Hz loop on the estimate in the arrays, and the attitude setpoint it leaves written into them."""
    pv = state.position[i, 0:6].tolist()
    est = Estimate(time_us, tuple(pv[0:3]), tuple(pv[3:6]), tuple(state.q[i].tolist()),
                   tuple(state.rates[i].tolist()), True, True)  # fmt: skip
    ap.estimate = est
    ap._outer_loop(est)
    sp = ap._att_sp
    if sp is not None:
        state.q_sp[i] = sp.quaternion
        state.setpoint[i] = (float(sp.yawspeed_ff_rad_s), sp.thrust)
    state.landed[i] = ap.land_detector.landed


def _to_arrays(aps: list, state: SharedState) -> None:
    for i, ap in enumerate(aps):
        a = ap.estimator.attitude
        state.q[i], state.rates[i], state.kinematic_acc[i] = a.q, a.rates, a.kinematic_acc_ned
        sp = ap._att_sp
        state.q_sp[i] = sp.quaternion
        state.setpoint[i] = (float(sp.yawspeed_ff_rad_s), sp.thrust)
        state.landed[i] = ap.land_detector.landed
        state.cut[i] = ap.mixer.saturated[0]


def _from_arrays(aps: list, sims: list, state: SharedState, period_us: int) -> None:
    for i, (ap, sim) in enumerate(zip(aps, sims, strict=True)):
        a = ap.estimator.attitude
        a.q, a.rates = tuple(state.q[i].tolist()), tuple(state.rates[i].tolist())
        ap.mixer.saturated = (bool(state.cut[i]), bool(state.cut[i]), False)
        ap.estimator._last_imu_us = sim.time_us - period_us  # the last IMU step was a period ago


def today_ticks(fleet: list, poller, ticks: int) -> float:
    return run(fleet, poller, ticks / fleet[0].control_rate_hz)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicles", type=int, default=64)
    ap.add_argument("--pairs", type=int, default=10)
    args = ap.parse_args(argv)
    fleet, poller, close = hovering_fleet(args.vehicles, min(FIRST_INSTANCE, 254 - args.vehicles))
    try:
        state = share_state([v.vehicle for v in fleet])
        ceiling_ticks(fleet, poller, state, 10)  # compiles step_all (cached)
        today, ceiling = [], []
        for _ in range(args.pairs):
            today.append(today_ticks(fleet, poller, TICKS_PER_BLOCK))
            ceiling.append(ceiling_ticks(fleet, poller, state, TICKS_PER_BLOCK))
        flying = sum(v.flying for v in fleet)
    finally:
        close()
    a, b = statistics.median(today), statistics.median(ceiling)
    ratio = statistics.median(c / t for t, c in zip(today, ceiling, strict=True))
    met = b <= TARGET_US
    print(f"batched-tick ceiling: {args.vehicles} vehicles ({flying} flying), {args.pairs} alternating pairs of "
          f"{TICKS_PER_BLOCK} ticks, one process")  # fmt: skip
    print(f"  today's tick (tick_all):   {a:6.1f} us per vehicle-tick (blocks {_runs(today)})")
    print(f"  the ceiling (step_all):    {b:6.1f} us per vehicle-tick (blocks {_runs(ceiling)})")
    print(f"  ceiling / today, paired median: {ratio:.3f}")
    print(f"the ceiling against the tick target <= {TARGET_US:g} us: {'met' if met else 'MISSED'}")
    return 0 if met else 1


def _runs(values: list[float]) -> str:
    return ", ".join(f"{x:.1f}" for x in values)


if __name__ == "__main__":
    raise SystemExit(main())
