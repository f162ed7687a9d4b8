"""ArduPilot's JSON simulator interface: a controller speaking ArduPilot's protocol flies our JSBSim vehicle over real
UDP sockets, in lockstep; bad packets are dropped and counted. Each behaviour is ArduPilot's, from
libraries/SITL/SIM_JSON.cpp (the parser), SIM_JSON.h (the servo packets) and examples/JSON/C++/libAP_JSON.cpp (the
frame counts)."""

from __future__ import annotations

import json
import math
import re
import socket
import threading
from pathlib import Path

import pytest

from mavfleet.sitl.airframe import load_airframe
from mavfleet.sitl.ardupilot_json import (
    MAGIC_16,
    ArduPilotJsonVehicle,
    ardupilot_defaults,
    servo_packet,
)
from mavfleet.sitl.hil import HilConfig
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.tools.examples import ardupilot_json_hover

HOVER_PWM = [1600] * 4


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Controller:
    """ArduPilot's side: a UDP socket that sends servo packets to the port and reads its answers."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(0.2)
        self.port = port

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, ("127.0.0.1", self.port))

    def answer(self) -> bytes | None:
        try:
            return self.sock.recv(4096)
        except TimeoutError:
            return None

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def port():
    clock = FakeClock()
    events: list[tuple[int, str]] = []
    v = ArduPilotJsonVehicle(QuadrotorSim("quad_x", seed=3), 7, ("127.0.0.1", 0), clock=clock,
                             on_event=lambda severity, text: events.append((severity, text)))  # fmt: skip
    ctl = Controller(v.local[1])
    yield v, ctl, clock, events
    ctl.close()
    v.close()


def exchange(v: ArduPilotJsonVehicle, ctl: Controller, data: bytes) -> bytes | None:
    """One packet from ArduPilot, served by a live fleet's tick (which waits a little for packets), and the answer if
    any."""
    ctl.send(data)
    v.tick()
    return ctl.answer()


def test_the_example_controller_hovers_our_vehicle_on_the_json_port() -> None:
    v = ArduPilotJsonVehicle(QuadrotorSim("quad_x", seed=5), 1, ("127.0.0.1", 0))
    out: dict = {}
    flier = threading.Thread(target=lambda: out.update(ardupilot_json_hover.fly(port=v.local[1], seconds=8.0)),
                             daemon=True)  # fmt: skip
    flier.start()
    heights = []
    try:
        while flier.is_alive() or v.sim.time_us < 8_000_000:
            v.step_in_lockstep(10.0)
            if v.sim.time_us % 100_000 == 0:
                heights.append(-v.sim.truth().position_ned_m[2])
            if not flier.is_alive() and v.lost:
                break
    finally:
        flier.join(5)
        v.close()
    assert not flier.is_alive()
    truth = v.sim.truth()
    n, e, d = truth.position_ned_m
    assert abs(-d - 2.0) < 0.1 and math.hypot(n, e) < 0.2, truth  # what the vehicle did, not what it was told
    assert max(heights) < 2.2  # no overshoot beyond a tenth of the climb
    assert v.stats.frames >= 8000 and v.stats.bad_packets == v.stats.bad_pwm == 0
    assert out["position"] == pytest.approx(list(truth.position_ned_m), abs=0.05)  # its last answer


def test_an_answer_is_one_compact_json_line_that_ardupilots_parser_reads(port) -> None:
    v, ctl, _clock, _events = port
    raw = exchange(v, ctl, servo_packet(0, HOVER_PWM))
    assert raw.startswith(b"\n") and raw.endswith(b"\n") and raw.count(b"\n") == 2  # between two newlines
    text = raw.decode()
    # SIM_JSON reads each vector with sscanf("[%f, %f, %f]") right after `"key":`: no space may follow a colon
    for key in ("gyro", "accel_body", "position", "velocity", "attitude"):
        assert re.search(rf'"{key}":\[[^\] ]+,[^\] ]+,[^\] ]+\]', text), (key, text)
    state = json.loads(text)
    assert state["timestamp"] == pytest.approx(0.001)  # one 1 kHz frame of physics
    ax, ay, az = state["imu"]["accel_body"]
    assert az == pytest.approx(-9.81, abs=0.3) and abs(ax) < 0.3 and abs(ay) < 0.3  # the specific force at rest
    assert all(math.isfinite(x) for key in ("position", "velocity", "attitude") for x in state[key])


def test_frame_counts_are_handled_as_ardupilots_example_handles_them(port) -> None:
    v, ctl, _clock, events = port
    first = exchange(v, ctl, servo_packet(0, HOVER_PWM))
    # the same count again is ArduPilot re-sending after a lost answer: the same answer, the physics unmoved
    assert exchange(v, ctl, servo_packet(0, HOVER_PWM)) == first
    assert v.stats.duplicates == 1 and v.sim.time_us == 1000
    # a jump: frames lost on the way, counted; the physics steps one frame
    state = json.loads(exchange(v, ctl, servo_packet(5, HOVER_PWM)))
    assert v.stats.missed_frames == 4 and state["timestamp"] == pytest.approx(0.002)
    # lower: ArduPilot restarted; said, and flown on
    state = json.loads(exchange(v, ctl, servo_packet(0, HOVER_PWM)))
    assert v.stats.restarts == 1 and state["timestamp"] == pytest.approx(0.003)
    assert any("ArduPilot restarted (frame 0 after 5)" in text for _, text in events)


def test_bad_packets_are_dropped_counted_and_said_once(port) -> None:
    v, ctl, _clock, events = port
    good = servo_packet(0, HOVER_PWM)
    assert exchange(v, ctl, good[:-1]) is None  # 39 bytes
    assert exchange(v, ctl, (MAGIC_16 + 1).to_bytes(2, "little") + good[2:]) is None  # another magic
    assert exchange(v, ctl, good[:2] + b"\0\0" + good[4:]) is None  # a frame rate of 0
    assert exchange(v, ctl, b"\xff" * 72) is None  # a 32-channel packet's size with garbage in it
    assert v.stats.bad_packets == 4 and v.sim.time_us == 0 and not v.started  # nothing stepped, nobody connected
    texts = [t for _, t in events]
    said = "JSON port: dropped a packet of 39 bytes (a servo packet has 40, or 72 with SERVO_32_ENABLE) (1 so far)"
    assert said in texts
    assert len(texts) == 1  # the first of a kind is said, then every 1000th
    assert exchange(v, ctl, good) is not None and v.started  # the port serves the next good packet


def test_a_pulse_out_of_range_is_flown_on_the_last_good_commands(port) -> None:
    v, ctl, _clock, events = port
    exchange(v, ctl, servo_packet(0, HOVER_PWM))
    held = list(v.commands)
    state = json.loads(exchange(v, ctl, servo_packet(1, [1600, 3000, 1600, 1600])))
    assert v.stats.bad_pwm == 1 and v.commands == held  # the frame is answered, the commands held
    assert state["timestamp"] == pytest.approx(0.002)
    assert any("motor pulse 3000 us outside 0 or 500..2200 us" in t for _, t in events)
    exchange(v, ctl, servo_packet(2, [1000, 1000, 1000, 1000]))
    assert v.commands == [0.0] * 4 and not v.armed  # MOT_PWM_MIN: stopped
    exchange(v, ctl, servo_packet(3, [2000, 0, 1500, 1000] + [1500] * 28))  # 32 channels; 0 us is no pulse
    assert v.commands == [1.0, 0.0, 0.5, 0.0] and v.armed


def test_a_silent_controller_is_lost_and_the_lockstep_resumes_when_it_comes_back(port) -> None:
    v, ctl, clock, events = port
    v.config = HilConfig(controller_timeout_s=1.0)
    exchange(v, ctl, servo_packet(0, HOVER_PWM))
    assert not v.tick()  # the control period waits for ArduPilot's frames
    clock.t = 1.5
    assert v.tick() and v.lost  # lost: the period flown unflown, the motors cut
    assert v.sim.time_us == 4000 and v.stats.lost == 1
    assert any("ArduPilot lost (no servo packet for 1 s), motors cut" in t for _, t in events)
    assert v.tick() and v.sim.time_us == 8000  # the physics runs on, a period a tick
    state = json.loads(exchange(v, ctl, servo_packet(1, HOVER_PWM)))
    assert not v.lost and state["timestamp"] == pytest.approx(0.009)
    assert any("ArduPilot regained, lockstep resumes" in t for _, t in events)


def test_frames_of_another_rate_step_whole_physics_periods_and_say_which_rate_to_set(port) -> None:
    v, ctl, _clock, events = port
    stamps = [json.loads(exchange(v, ctl, servo_packet(k, HOVER_PWM, frame_rate_hz=1200)))["timestamp"]
              for k in range(12)]  # fmt: skip
    assert stamps[-1] == pytest.approx(0.010)  # 12 frames of 1/1200 s: 10 physics periods of 1 ms
    # two frames (the first, and the sixth) step no physics: their answer repeats the time, and ArduPilot's clock waits
    assert stamps[0] == 0.0 and len(set(stamps)) == 11
    assert any("set SIM_RATE_HZ 1000" in t for _, t in events)


def test_the_ardupilot_parameters_describe_our_quad_x() -> None:
    params = ardupilot_defaults(load_airframe("quad_x"))
    assert params["FRAME_CLASS"] == 1 and params["FRAME_TYPE"] == 1  # quad, X
    assert [params[f"SERVO{k}_FUNCTION"] for k in range(1, 5)] == [33, 34, 35, 36]  # Motor1..4
    assert params["MOT_PWM_MIN"] == 1000 and params["MOT_PWM_MAX"] == 2000 and params["MOT_THST_EXPO"] == 1.0
    # the throttle whose motor output (AP_MotorsMulticopter::thrust_to_actuator: MOT_SPIN_MIN + (MOT_SPIN_MAX -
    # MOT_SPIN_MIN) sqrt(throttle) with MOT_THST_EXPO 1) is the hover command, 0.644
    spin_min, spin_max = params["MOT_SPIN_MIN"], params["MOT_SPIN_MAX"]
    hover_output = spin_min + (spin_max - spin_min) * math.sqrt(params["MOT_THST_HOVER"])
    assert hover_output == pytest.approx(load_airframe("quad_x").hover_command, abs=0.002)
    assert params["SIM_RATE_HZ"] == 1000


def test_mavfleet_airframe_prints_the_parameters_each_autopilot_loads(capsys) -> None:
    from mavfleet.tools.cli import main

    assert main(["airframe", "quad_x", "--for", "ardupilot"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("# ") and all(len(line.split()) == 2 for line in lines[1:])  # a .parm file
    assert {"FRAME_CLASS 1", "FRAME_TYPE 1", "SERVO1_FUNCTION 33", "MOT_THST_EXPO 1", "SIM_RATE_HZ 1000"} <= set(lines)
    assert main(["airframe", "quad_x", "--for", "ardupilot", "--physics-rate", "500"]) == 0
    assert "SIM_RATE_HZ 500" in capsys.readouterr().out.splitlines()
    assert main(["airframe", "quad_x"]) == 0  # PX4's, as an airframe file sets them
    lines = capsys.readouterr().out.splitlines()
    assert "param set-default CA_ROTOR_COUNT 4" in lines and "param set-default THR_MDL_FAC 1" in lines
    assert main(["airframe", "quad_x", "--for", "ardupilot", "--physics-rate", "333"]) == 2
    assert "--physics-rate = 333: must be a multiple" in capsys.readouterr().err


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_lockstep_fleet_steps_a_json_vehicle_beside_ours_on_one_clock() -> None:
    from mavfleet.logs.geodesy import PX4_DEFAULT_HOME
    from mavfleet.sitl.lockstep import LockstepFleet, LockstepVehicle

    port = _free_udp_port()
    ours = LockstepVehicle(1, PX4_DEFAULT_HOME, 1)
    theirs = LockstepVehicle(2, PX4_DEFAULT_HOME, 2, hil_port=port, hil_protocol="ardupilot")
    fleet = LockstepFleet([ours, theirs])
    ended: list[str] = []

    def fly() -> None:  # longer than the fleet steps: it ends when the closed fleet stops answering
        try:
            ardupilot_json_hover.fly(port=port, seconds=4.0, give_up_after_s=2.0)
        except TimeoutError as e:
            ended.append(str(e))

    flier = threading.Thread(target=fly, daemon=True)
    flier.start()
    try:
        for _ in range(3 * 250):
            fleet.step()
        assert fleet.is_hil(2) and fleet.vehicle(2) is None and not fleet.is_hil(1)
        assert {v.physics.time_us for v in fleet.vehicles} == {3_000_000}  # one clock, a control period a step
        assert -fleet.truth(2).position_ned_m[2] > 1.0  # ArduPilot's side flew it up meanwhile
    finally:
        fleet.close()
        flier.join(10)
    assert ended == [f"no answer from the simulator at udp 127.0.0.1:{port} for 2 s"]


def test_a_lockstep_json_vehicle_whose_ardupilot_never_comes_stops_the_run_naming_the_port() -> None:
    from mavfleet.logs.geodesy import PX4_DEFAULT_HOME
    from mavfleet.sitl.lockstep import LockstepFleet, LockstepVehicle

    port = _free_udp_port()
    fleet = LockstepFleet([LockstepVehicle(1, PX4_DEFAULT_HOME, 1, hil_port=port, hil_protocol="ardupilot")],
                          hil_connect_timeout_s=0.5)  # fmt: skip
    try:
        with pytest.raises(TimeoutError, match=rf"vehicle 1: no ArduPilot SITL sent to the JSON port udp "
                                               rf"127.0.0.1:{port} within 0.5 s"):  # fmt: skip
            fleet.step()
    finally:
        fleet.close()


def test_a_fleets_json_ports_follow_ardupilot_sitls_instances_and_a_scenario_says_its_protocol(tmp_path) -> None:
    from mavfleet.sitl.fleet_config import FleetConfig
    from mavfleet.tools.scenario import load_scenario
    from mavfleet.tools.sitl_cli import scenario_fleet

    cfg = FleetConfig(count=2, first_instance=3, hil="ardupilot")
    assert [cfg.hil_port(i) for i in cfg.instances()] == [9032, 9042]  # 9002 + 10 i: ArduPilot SITL's -I i
    assert FleetConfig(count=2, first_instance=3, hil="px4").hil_port(3) == 4563
    tiny = (Path(__file__).parents[1] / "scenarios" / "tiny.toml").read_text()
    marker = "start_ned_m = [-2.0, -2.0]"
    path = tmp_path / "tiny_ardupilot.toml"
    path.write_text(tiny.replace(marker, f'hil = "ardupilot"\n{marker}'))
    placed = scenario_fleet(load_scenario(path), first_instance=20)
    assert placed["hil"] == "ardupilot" and placed["hil_sysids"] == (22,)
    path.write_text(tiny.replace(marker, f'hil = "ardupilot"\nhil_port = 9012\n{marker}'))
    with pytest.raises(ValueError, match=r"vehicle 2: hil_port = 9012: a live fleet serves this vehicle's "
                                         r"simulator port on 9212 \(9002 \+ 10 x instance\)"):  # fmt: skip
        scenario_fleet(load_scenario(path), first_instance=20)
    mixed = tiny.replace(marker, f'hil = "ardupilot"\n{marker}').replace(
        "start_ned_m = [0.0, 0.0]", 'hil = "px4"\nstart_ned_m = [0.0, 0.0]'
    )
    path.write_text(mixed)
    with pytest.raises(ValueError, match=r"hil = 'ardupilot' and 'px4': a live fleet serves one simulator protocol"):
        scenario_fleet(load_scenario(path))
