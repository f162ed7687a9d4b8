"""The gray-box port: an external controller flies our JSBSim vehicle over PX4's simulator protocol,
on a real TCP socket, in lockstep."""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink.links import TcpServerLink
from mavfleet.sitl.hil import ACCEL, BARO, GYRO, MAG, HilConfig, HilVehicle
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.tools.examples.connection import SimulatorConnection
from mavfleet.tools.examples.px4_protocol_hover import HoverController


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def serve(seed: int = 3, clock=None) -> tuple[HilVehicle, SimulatorConnection]:
    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    port = link._server.getsockname()[1]
    hil = HilVehicle(QuadrotorSim("quad_x", seed=seed), 1, link, clock=clock or FakeClock())
    conn = SimulatorConnection("127.0.0.1", port, sysid=1)
    return hil, conn


def serve_on_a_clock() -> tuple[FakeClock, HilVehicle, SimulatorConnection, list[tuple[object, str]]]:
    """serve() on a clock the test moves, with every event the simulator port raises collected."""
    clock = FakeClock()
    hil, conn = serve(clock=clock)
    events: list[tuple[object, str]] = []
    hil._on_event = lambda severity, text: events.append((severity, text))
    return clock, hil, conn, events


def next_sensor(hil: HilVehicle, conn: SimulatorConnection, budget: int = 200):
    """Tick the simulator until it sends a HIL_SENSOR, then read it on the controller's side."""
    sent = hil.stats.sensors_out
    for _ in range(budget):
        hil.tick()
        if hil.stats.sensors_out > sent:
            return conn.next_sensor(timeout_s=2.0)
    raise AssertionError("the simulator sent no HIL_SENSOR")


def hover(seed: int, seconds: float) -> tuple[HilVehicle, list[tuple[float, float, float]]]:
    hil, conn = serve(seed)
    ctl = HoverController()
    conn.hello()
    track = []
    try:
        for _ in range(round(seconds * 250)):
            s = next_sensor(hil, conn)
            conn.actuators(s.time_usec, ctl.step(s))
            track.append(hil.sim.truth().position_ned_m)
    finally:
        conn.close()
        hil.close()
    return hil, track


def test_the_example_controller_hovers_at_2_m_in_lockstep_and_the_same_seed_flies_the_same_track() -> None:
    hil, track = hover(seed=3, seconds=15.0)
    assert hil.stats.steps >= 15 * 250 - 1 and hil.stats.bad_frames == hil.stats.bad_controls == 0
    heights = [-p[2] for p in track[-250 * 3 :]]  # the last 3 s
    assert min(heights) > 1.7 and max(heights) < 2.3, (min(heights), max(heights))
    roll, pitch, _ = hil.sim.truth().euler_rad
    assert max(abs(roll), abs(pitch)) < math.radians(5)  # level (with no position loop it drifts: 4.4 m in 15 s)
    _, again = hover(seed=3, seconds=2.0)
    assert again == track[: len(again)]  # lockstep: wall time plays no part


def test_the_simulator_waits_for_the_controllers_first_frame_and_speaks_px4s_units() -> None:
    hil, conn = serve()
    try:
        for _ in range(10):
            hil.tick()
        assert hil.stats.sensors_out == 0 and not hil.started  # silent until the controller says hello
        conn.hello()
        s = next_sensor(hil, conn)
        assert s.id == 0 and s.fields_updated & (ACCEL | GYRO) == ACCEL | GYRO
        assert s.time_usec > 0  # PX4's vehicle_imu refuses a sample stamped 0
        assert s.zacc == pytest.approx(-9.81, abs=0.3) and 900 < s.abs_pressure < 1100  # m/s^2, hPa
        seen_mag = seen_baro = False
        for _ in range(300):  # 1.2 s: the 50 Hz sensors and the 10 Hz GPS come along
            conn.actuators(s.time_usec, [0.0] * 4, armed=False)
            s = next_sensor(hil, conn)
            seen_mag |= s.fields_updated & MAG == MAG
            seen_baro |= s.fields_updated & BARO == BARO
        assert seen_mag and seen_baro
        assert hil.stats.steps > 250 and hil.sim.truth().position_ned_m[2] == pytest.approx(0.0, abs=0.05)
        gps, state = conn.last["HIL_GPS"], conn.last["HIL_STATE_QUATERNION"]
    finally:
        conn.close()
        hil.close()
    home = hil.sim.home
    assert gps.fix_type == 3 and abs(gps.lat - home.lat_deg * 1e7) < 100 and abs(gps.lon - home.lon_deg * 1e7) < 100
    assert abs(gps.alt - home.alt_m * 1000) < 3000 and 0 < gps.eph < 1000  # mm; cm
    assert state.attitude_quaternion[0] == pytest.approx(1.0, abs=0.01) and abs(state.vz) < 10  # cm/s
    assert state.zacc == pytest.approx(-1000, abs=30)  # mG: at rest the accelerometer reads -1 g


def test_bad_controls_and_foreign_systems_are_dropped_and_counted_and_nothing_goes_nan() -> None:
    hil, conn = serve()
    stranger = M.MAVLink(None, srcSystem=77, srcComponent=1)
    try:
        conn.hello()
        s = next_sensor(hil, conn)
        conn.actuators(s.time_usec, [math.nan, 0.5, 0.5, 0.5])
        conn.actuators(s.time_usec, [2.0, 0.5, 0.5, 0.5])
        conn.sock.sendall(stranger.hil_actuator_controls_encode(s.time_usec, [1.0] * 16, 128, 1).pack(stranger))
        conn.sock.sendall(b"\xfd\x09garbage-that-is-no-frame" * 3)
        for _ in range(20):
            hil.tick()
        assert hil.stats.bad_controls == 2 and hil.stats.foreign == 1 and hil.stats.bad_frames >= 1
        assert hil.stats.steps == 0  # none of it counted as the controls it waits for
        for _ in range(3):  # the parser resynchronises on the stream: a frame after garbage may go with it
            conn.actuators(s.time_usec, [0.6] * 4)
        s = next_sensor(hil, conn)
        assert all(math.isfinite(x) for x in hil.sim.truth().position_ned_m)
    finally:
        conn.close()
        hil.close()


def test_a_silent_controller_is_lost_the_motors_cut_and_the_vehicle_runs_on() -> None:
    clock, hil, conn, events = serve_on_a_clock()
    try:
        conn.hello()
        ctl = HoverController()
        for _ in range(250 * 6):  # up at 2 m
            s = next_sensor(hil, conn)
            conn.actuators(s.time_usec, ctl.step(s))
        for _ in range(5):  # the last answer still steps once
            hil.tick()
        steps = hil.stats.steps
        for _ in range(50):  # then the controller says nothing: the simulator waits (lockstep)...
            hil.tick()
        assert hil.stats.steps == steps and not hil.lost
        clock.t += HilConfig().controller_timeout_s + 0.1  # ... until the timeout
        for _ in range(250 * 3):
            hil.tick()
        assert hil.lost and any("controller lost" in text for _, text in events)
        assert hil.stats.steps > steps + 700  # it ran on without the controller
        assert -hil.sim.truth().position_ned_m[2] < 0.2  # motors cut: it came down
    finally:
        conn.close()
        hil.close()


def test_the_timeout_counts_from_the_first_controls_so_a_late_starting_controller_is_not_lost() -> None:
    """PX4 starts its modules once the TCP connection is up: its first HIL_ACTUATOR_CONTROLS may come seconds
    after its HEARTBEAT, and that is no loss."""
    clock, hil, conn, events = serve_on_a_clock()
    try:
        conn.hello()
        s = next_sensor(hil, conn)
        clock.t += 3 * HilConfig().controller_timeout_s  # the first controls are late
        for _ in range(20):
            hil.tick()
        assert not hil.lost and hil.stats.steps == 0
        conn.actuators(s.time_usec, [0.0] * 4)
        next_sensor(hil, conn)
        assert hil.stats.steps == 1 and not any("lost" in text or "regained" in text for _, text in events)
    finally:
        conn.close()
        hil.close()


def test_a_controller_that_never_connects_leaves_the_port_open_and_costs_nothing() -> None:
    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    hil = HilVehicle(QuadrotorSim("quad_x", seed=1), 1, link, clock=FakeClock())
    try:
        for _ in range(100):
            assert not hil.tick()
        probe = socket.create_connection(link._server.getsockname(), timeout=1.0)
        probe.close()
    finally:
        hil.close()


def test_the_paper_table1_controller_flies_the_5_m_square_on_the_twelve_outputs() -> None:
    """Table 1 flavour: DEBUG_FLOAT_ARRAY "table1" out (12 outputs), "table1in" in (4 rpm terms), lockstep."""
    from mavfleet.sitl.hil import table1_outputs
    from mavfleet.tools.examples.table1_square import SQUARE_M, Table1Controller

    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    hil = HilVehicle(QuadrotorSim("quad_x", seed=5), 1, link, clock=FakeClock(), protocol="table1")
    conn = SimulatorConnection("127.0.0.1", link._server.getsockname()[1])
    ctl = Table1Controller()
    conn.hello()
    errors, last_us = [], None
    try:
        for corner, (n, e) in enumerate(SQUARE_M):
            ctl.target = (n, e, -2.0)
            for _ in range(round((8.0 if corner == 0 else 5.0) * 250)):
                sent = hil.stats.sensors_out
                while hil.stats.sensors_out == sent:
                    hil.tick()
                m = conn.next_message("DEBUG_FLOAT_ARRAY", timeout_s=2.0)
                assert m.name == "table1" and list(m.data[:12]) == pytest.approx(table1_outputs(hil.sim.truth()))
                dt = 0.004 if last_us is None else (m.time_usec - last_us) * 1e-6
                last_us = m.time_usec
                conn.table1(m.time_usec, ctl.step(list(m.data[:12]), dt))
            errors.append(math.dist((n, e, -2.0), hil.sim.truth().position_ned_m))
    finally:
        conn.close()
        hil.close()
    assert max(errors) < 0.3, errors  # each corner reached and held
    assert hil.stats.bad_controls == 0 and hil.stats.steps > 25 * 250 - 5


def test_our_autopilots_simulator_side_drops_garbage_and_nan_samples_and_still_answers_each_sample() -> None:
    from mavfleet.autopilot import Autopilot, ParameterStore
    from mavfleet.autopilot.simulator_mavlink import LOCKSTEP_FLAG, SimulatorLink
    from mavfleet.sitl.airframe import autopilot_defaults, load_airframe

    defaults = autopilot_defaults(load_airframe("quad_x"))
    ours, simulator = socket.socketpair()
    client = SimulatorLink(ours, lambda: Autopilot(ParameterStore(None, defaults)), 7, [])
    mav = M.MAVLink(None, srcSystem=1, srcComponent=51)

    def sensor(t_us: int, az: float) -> bytes:
        return mav.hil_sensor_encode(t_us, 0.0, 0.0, az, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.25, 0.0, 0.0, 15.0,
                                     ACCEL | GYRO | MAG | BARO, 0).pack(mav)  # fmt: skip

    simulator.sendall(b"garbage, not mavlink" + sensor(4000, math.nan) + sensor(8000, -9.81))
    simulator.shutdown(socket.SHUT_WR)  # the simulator is done: run() returns at the end of the stream
    client.run(idle_timeout_s=5.0)
    answers = M.MAVLink(None)
    answers.robust_parsing = True
    back = [m for m in answers.parse_buffer(simulator.recv(65536)) or [] if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    client.close()
    simulator.close()
    assert client.stats.bad_sensors == 1 and client.stats.sensors == 1 and client.stats.bad_frames >= 1
    assert [m.time_usec for m in back] == [4000, 8000]  # the NaN sample is answered (the lockstep goes on), not flown
    assert all(m.flags & LOCKSTEP_FLAG and m.mode & 128 == 0 and max(m.controls) == 0.0 for m in back)  # disarmed
    assert client.autopilot.estimate is not None and math.isfinite(client.autopilot.estimate.quaternion[0])
