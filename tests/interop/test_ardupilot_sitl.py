"""A real ArduCopter SITL flies mavfleet vehicles over ArduPilot's JSON interface, for users who have built ArduPilot:
`ARDUPILOT_SITL=/path/to/ardupilot/build/sitl/bin/arducopter python -m pytest tests/interop/test_ardupilot_sitl.py`
(and ARDUPILOT_DEFAULTS=/path/to/ardupilot/Tools/autotest/default_params/copter.parm for the defaults sim_vehicle.py
gives it). Skipped without it: no ArduPilot binary ships with mavfleet or is built by it.

ArduCopter instance i (`-I i`) sends its servo packets to UDP 9002 + 10 i, where `mavfleet sitl --hil ardupilot
--first-instance i` (or a scenario vehicle with hil = "ardupilot") listens, and serves MAVLink on TCP 5760 + 10 i,
waiting for a client there before it runs (libraries/AP_HAL_SITL/SITL_cmdline.cpp, UARTDriver).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from mavfleet.formation.dialects import CopterMode
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.tools.formation_run import format_table
from mavfleet.tools.scenario import bundled_scenarios, load_scenario
from tests.interop.conftest import sitl_command
from tests.strict import run_lockstep

ARDUCOPTER = os.environ.get("ARDUPILOT_SITL")
DEFAULTS = os.environ.get("ARDUPILOT_DEFAULTS")
INSTANCE = 60  # JSON 9602, MAVLink TCP 6360: clear of an ArduPilot SITL a developer runs as instance 0
pytestmark = pytest.mark.skipif(not ARDUCOPTER or not Path(ARDUCOPTER).is_file(),
                                reason="set ARDUPILOT_SITL to a built ArduCopter SITL binary (arducopter)")  # fmt: skip


def arducopter(tmp_path: Path, instance: int, home: tuple[float, float, float], sysid: int = 1) -> subprocess.Popen:
    """ArduCopter SITL instance on the JSON model, with our frame's parameters (mavfleet airframe --for ardupilot)
    after the defaults, and its sysid (every ArduPilot boots as 1; `--sysid` sets SYSID_THISMAV in 4.5, MAV_SYSID
    from 4.7, libraries/AP_HAL_SITL/SITL_cmdline.cpp); it has opened its MAVLink port (and waits for a
    client there) when this returns."""
    folder = tmp_path / f"arducopter{instance}"
    folder.mkdir()
    params = folder / "quad_x.parm"
    frame = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "airframe", "quad_x", "--for", "ardupilot"],
                           capture_output=True, text=True, check=True).stdout  # fmt: skip
    params.write_text(frame)
    defaults = ",".join(filter(None, [DEFAULTS, str(params)]))
    lat, lon, alt = home
    log = folder / "arducopter.log"  # a file, not a pipe nobody reads once it runs (a full pipe would stop it)
    with log.open("w") as out:
        proc = subprocess.Popen([ARDUCOPTER, "--model", "JSON:127.0.0.1", "-I", str(instance), "-w", "--sysid",
                                 str(sysid), "--home", f"{lat:.7f},{lon:.7f},{alt:.1f},0", "--defaults", defaults],
                                cwd=folder, stdout=out, stderr=subprocess.STDOUT)  # fmt: skip
    deadline = time.monotonic() + 30
    while "Waiting for connection" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert "Waiting for connection" in log.read_text(), log.read_text()
    return proc


def stop(proc: subprocess.Popen) -> None:
    """End an ArduCopter: SIGTERM, then SIGKILL, for one blocked waiting on its simulator ("No JSON sensor message
    received, resending servos") does not leave that loop for a SIGTERM."""
    proc.terminate()
    try:
        proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate(timeout=10)


def wait_for(m, predicate, timeout_s: float, what: str, kind: str | None = None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=kind, blocking=True, timeout=1)
        if msg is not None and predicate(msg):
            return msg
    raise AssertionError(f"ArduCopter: no {what} within {timeout_s:g} s")


def arm_in_guided(m, sysid: int, timeout_s: float) -> None:
    """GUIDED, then armed in it: asked again every 2 s until the HEARTBEAT says both. ArduCopter resets a mode set
    during its boot to STABILIZE at "ArduPilot Ready" (and arms in STABILIZE, where NAV_TAKEOFF is refused), and refuses
    to arm until its EKF uses the GPS ("Arm: Need Position Estimate", some 40 s after boot on our physics)."""
    deadline, last_ask, mode, armed, refusals = time.monotonic() + timeout_s, 0.0, None, False, []
    while time.monotonic() < deadline:
        msg = m.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=1)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            refusals = [*refusals[-3:], msg.text]
        elif msg is not None and msg.get_srcSystem() == sysid:
            mode, armed = msg.custom_mode, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if mode == CopterMode.GUIDED and armed:
                return
        if time.monotonic() - last_ask >= 2.0:
            last_ask = time.monotonic()
            if mode != CopterMode.GUIDED:
                m.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                        CopterMode.GUIDED, 0, 0, 0, 0, 0)  # fmt: skip
            elif not armed:
                m.mav.command_long_send(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    raise AssertionError(f"ArduCopter: not armed in GUIDED within {timeout_s:g} s (mode {mode}, armed {armed}; "
                         f"last texts {refusals})")  # fmt: skip


def test_arducopter_takes_off_holds_and_lands_our_vehicle(tmp_path: Path, capsys) -> None:
    fleet = subprocess.Popen([*sitl_command("--hil", "ardupilot", "--count", "1"), "--first-instance", str(INSTANCE)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    from mavfleet.logs.geodesy import PX4_DEFAULT_HOME

    ap = arducopter(tmp_path, INSTANCE, PX4_DEFAULT_HOME.astuple(), sysid=INSTANCE + 1)
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5760 + 10 * INSTANCE}", source_system=245)
    try:
        hb = m.wait_heartbeat(timeout=60)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        sysid = m.target_system
        assert sysid == INSTANCE + 1, f"ArduCopter is sysid {sysid}, not the {INSTANCE + 1} it was given"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                100_000, 0, 0, 0, 0, 0)  # fmt: skip
        arm_in_guided(m, sysid, timeout_s=120)
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, 5.0)
        wait_for(m, lambda p: p.z < -4.7, 30, "climb to 5 m", "LOCAL_POSITION_NED")
        start = wait_for(m, lambda p: True, 5, "position", "LOCAL_POSITION_NED")
        deadline, worst = time.monotonic() + 10, 0.0
        while time.monotonic() < deadline:  # the hold: within 0.5 m of where the climb ended
            p = wait_for(m, lambda p: True, 5, "position", "LOCAL_POSITION_NED")
            worst = max(worst, math.dist((p.x, p.y, p.z), (start.x, start.y, start.z)))
        with capsys.disabled():
            print(f"\nArduCopter held within {worst:.2f} m of where its climb ended, for 10 s")
        assert worst < 0.5, f"held within {worst:.2f} m"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                CopterMode.LAND, 0, 0, 0, 0, 0)  # fmt: skip
        wait_for(m, lambda h: h.get_srcSystem() == sysid and not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60,
                 "landing and disarm", "HEARTBEAT")  # fmt: skip
    finally:
        m.close()
        fleet.terminate()
        stop(ap)
        fleet_out, _ = fleet.communicate(timeout=30)
    assert f"vehicle {INSTANCE + 1}: JSON port: ArduPilot connected" in fleet_out, fleet_out
    assert "JSON port: dropped" not in fleet_out and "JSON port: motor pulse" not in fleet_out, fleet_out
    assert "ArduPilot lost" not in fleet_out and "dropped frames 0" in fleet_out, fleet_out


def test_the_paper_mission_flown_by_two_arducopters_commanded_by_the_daemon(tmp_path: Path, capsys) -> None:
    text = bundled_scenarios()["paper"].read_text()
    scenario = load_scenario(bundled_scenarios()["paper"])
    for marker, k in (("start_ned_m = [0.0, 0.0]", 0), ("start_ned_m = [-2.0, -2.0]", 1)):
        assert marker in text
        i = INSTANCE + 2 + k
        text = text.replace(marker, f'hil = "ardupilot"\nhil_port = {9002 + 10 * i}\n'
                            f'url = "tcp://127.0.0.1:{5760 + 10 * i}"\n{marker}', 1)  # fmt: skip
    path = tmp_path / "paper_ardupilot.toml"
    path.write_text(text)
    plane = LocalTangentPlane(scenario.simulation.origin)
    copters = [arducopter(tmp_path, INSTANCE + 2 + k,
                          plane.to_lat_lon_alt(*scenario.simulation.vehicle(k + 1).start_ned_m, 0.0), sysid=k + 1)
               for k in (0, 1)]  # fmt: skip
    try:
        result = run_lockstep(load_scenario(path))
    finally:
        for c in copters:
            stop(c)
    with capsys.disabled():
        print("\n" + format_table(result))  # Table 2, ArduCopter flying both vehicles
    assert "landed and disarmed" in result.log[-1], result.log[-5:]
    v1, v2 = result.followers
    assert v2.whole.rms_x_m < 1.0 and v2.whole.rms_y_m < 1.0, v2.whole  # a formation, however ArduCopter flies it
