"""`mavfleet sitl --hil`: the fleet serves PX4's simulator protocol; an external controller (the example, a
real TCP client) flies one vehicle while the other instance waits for its own controller."""

from __future__ import annotations

import math
import subprocess
import time
from itertools import pairwise

import pytest

from mavfleet.tools.examples.px4_protocol_hover import fly
from tests.interop.conftest import sitl_command

FIRST = 100  # simulator ports 4660.., clear of a PX4 SITL a developer may run on 4560 and of the other tests


def test_the_example_flies_a_fleet_vehicle_on_the_simulator_port_and_a_silent_one_is_reported() -> None:
    proc = subprocess.Popen(
        [*sitl_command(),
         "--hil", "--count", "2", "--first-instance", str(FIRST),
         "--speed", "4", "--hil-timeout", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        height = fly("127.0.0.1", 4560 + FIRST, seconds=8.0)  # retries until the fleet listens
        assert 1.6 < height < 2.4, height
        time.sleep(2.0)  # the example is gone: its vehicle's controller is lost after --hil-timeout
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert f"tcp 127.0.0.1:{4560 + FIRST}" in out and f"tcp 127.0.0.1:{4561 + FIRST}" in out
    assert f"vehicle {FIRST + 1}: Simulator: controller (system 1) connected" in out
    assert f"vehicle {FIRST + 1}: Simulator: controller lost" in out, out
    assert f"vehicle {FIRST + 2}" not in out.split("Ctrl-C stops", 1)[1]  # nobody connected to it: nothing to say


def test_hil_refuses_what_belongs_to_our_autopilot() -> None:
    done = subprocess.run([*sitl_command(),
                           "--hil", "--param", "MPC_XY_P=1"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and "--hil: --param is not supported" in done.stderr


@pytest.mark.slow
def test_the_table1_example_flies_its_square_on_a_fleet_vehicle() -> None:
    from mavfleet.tools.examples.table1_square import fly as fly_square

    proc = subprocess.Popen(
        [*sitl_command(),
         "--hil", "table1", "--first-instance", str(FIRST + 5),
         "--speed", "8"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        misses = fly_square("127.0.0.1", 4560 + FIRST + 5, hold_s=6.0)
    finally:
        proc.terminate()
        proc.communicate(timeout=20)
    assert len(misses) == 5 and max(misses) < 0.5, misses


def test_two_hil_vehicles_and_two_of_our_autopilots_fly_side_by_side_in_one_fleet() -> None:
    from pymavlink import mavutil

    first = FIRST + 10  # sysids first+1..first+4: the first two serve the simulator port, the others fly ours
    ours_id = first + 3
    proc = subprocess.Popen(
        [*sitl_command(),
         "--hil", "--hil-sysid", f"{first + 1},{first + 2}",
         "--count", "4",
         "--first-instance", str(first), "--speed", "4"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    ours = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + first + 2}", source_system=255)
    try:
        assert ours.wait_heartbeat(timeout=30).get_srcSystem() == ours_id  # an autopilot of ours, on its API port
        armed = False
        for _ in range(120):  # its estimator converges, then it arms and climbs
            ours.mav.command_long_send(ours_id, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = ours.recv_match(type="COMMAND_ACK", blocking=True, timeout=1)
            if ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
                armed = True
                break
            time.sleep(0.25)  # a refusal comes at once: ask again a quarter of a second later
        assert armed
        ours.mav.command_long_send(ours_id, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan,
                                   math.nan, math.nan)  # fmt: skip
        heights = [fly("127.0.0.1", 4560 + first + k, seconds=6.0) for k in (0, 1)]  # both HIL vehicles, in turn
        climbed = _climbed(ours, -1.0, timeout_s=15.0)
    finally:
        ours.close()
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert all(1.6 < h < 2.4 for h in heights), heights
    assert climbed  # ours took off meanwhile
    assert f"tcp 127.0.0.1:{4560 + first}" in out and f"{14580 + first + 2} -> {14540 + first + 2}" in out


def _climbed(conn, below_z: float, timeout_s: float) -> bool:
    """A LOCAL_POSITION_NED above the given height (z below below_z) arrives in time (the queue drains)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1)
        if m is not None and m.z < below_z:
            return True
    return False


def test_a_hil_fleet_is_recorded_state_frames_and_events(tmp_path) -> None:
    from mavfleet.logs import LogReader

    log = tmp_path / "hil.mcap"
    proc = subprocess.Popen(
        [*sitl_command(),
         "--hil", "--first-instance", str(FIRST + 20),
         "--speed", "4", "--record", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        fly("127.0.0.1", 4560 + FIRST + 20, seconds=5.0)
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
    sysid = FIRST + 21
    messages = list(LogReader(log).messages())
    states = [m.decode() for m in messages if m.topic == f"/vehicle{sysid}/state"]
    assert len(states) >= 5 * 250 and states[-1]["mode"] == "HIL" and states[-1]["armed"]
    assert min(s["position_ned_m"][2] for s in states) < -1.5  # it climbed to the example's 2 m
    assert {s["time_us"] - r["time_us"] for r, s in pairwise(states)} == {4000}  # every step, lockstep
    topics = {m.topic for m in messages}
    assert {f"/vehicle{sysid}/mavlink/hil/in", f"/vehicle{sysid}/mavlink/hil/out", f"/vehicle{sysid}/events"} <= topics
    events = [m.decode()["message"] for m in messages if m.topic == f"/vehicle{sysid}/events"]
    assert any("controller (system 1) connected" in e for e in events)


def test_an_ardupilot_json_fleet_is_flown_by_its_controller_and_recorded(tmp_path) -> None:
    import json

    from mavfleet.logs import LogReader
    from mavfleet.tools.examples import ardupilot_json_hover

    first = FIRST + 25  # JSON ports 9002 + 10 x 125.., ArduPilot SITL's for -I 125
    log = tmp_path / "ardupilot.mcap"
    proc = subprocess.Popen(
        [*sitl_command(),
         "--hil", "ardupilot", "--count", "2", "--first-instance", str(first),
         "--hil-timeout", "1", "--record", str(log)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        state = ardupilot_json_hover.fly("127.0.0.1", 9002 + 10 * first, seconds=5.0)  # re-sends until it listens
        time.sleep(1.5)  # the example is gone: lost after --hil-timeout
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    assert -state["position"][2] > 1.5, state
    assert f"udp 127.0.0.1:{9002 + 10 * first}" in out and f"udp 127.0.0.1:{9002 + 10 * (first + 1)}" in out
    assert f"sim_vehicle.py -v ArduCopter --model JSON -I {first} -l " in out
    sysid = first + 1
    assert f"vehicle {sysid}: JSON port: ArduPilot connected from 127.0.0.1:" in out
    assert f"vehicle {sysid}: JSON port: ArduPilot lost (no servo packet for 1 s), motors cut" in out
    assert f"vehicle {sysid + 1}" not in out.split("Ctrl-C stops", 1)[1]  # nobody flew it: nothing to say
    messages = list(LogReader(log).messages())
    states = [m.decode() for m in messages if m.topic == f"/vehicle{sysid}/state"]
    flown = [s for s in states if s["mode"] == "ArduPilot JSON" and s["armed"]]
    assert len(flown) >= 5 * 250 and min(s["position_ned_m"][2] for s in flown) < -1.5
    assert {s["time_us"] - r["time_us"] for r, s in pairwise(states)} == {4000}  # every control period
    servo = [m for m in messages if m.topic == f"/vehicle{sysid}/ardupilot/servo"]
    answers = [m for m in messages if m.topic == f"/vehicle{sysid}/ardupilot/state"]
    assert len(servo) >= 5000 and len(answers) >= 5000  # each 1 kHz frame and its answer
    assert json.loads(answers[-1].data)["timestamp"] > 5.0
    # its ULog holds what we know of it, and says what it lacks: the estimate is ArduPilot's, not in our log
    from pyulog import ULog

    from mavfleet.tools.ulog_export import write_ulogs

    [(path, missing)] = write_ulogs(log, tmp_path / "ulog")  # the other never stepped: no state, no ULog
    names = {d.name for d in ULog(str(path)).data_list}
    assert {"vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth", "actuator_motors"} <= names
    assert "vehicle_local_position" in missing and "vehicle_local_position" not in names
