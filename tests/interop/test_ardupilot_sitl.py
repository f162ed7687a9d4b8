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
    and its sysid (every ArduPilot boots as 1) after the defaults; it has opened its MAVLink port (and waits for a
    client there) when this returns."""
    folder = tmp_path / f"arducopter{instance}"
    folder.mkdir()
    params = folder / "quad_x.parm"
    frame = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "airframe", "quad_x", "--for", "ardupilot"],
                           capture_output=True, text=True, check=True).stdout  # fmt: skip
    params.write_text(f"{frame}SYSID_THISMAV {sysid}\n")
    defaults = ",".join(filter(None, [DEFAULTS, str(params)]))
    lat, lon, alt = home
    proc = subprocess.Popen([ARDUCOPTER, "--model", "JSON:127.0.0.1", "-I", str(instance), "-w",
                             "--home", f"{lat:.7f},{lon:.7f},{alt:.1f},0", "--defaults", defaults],
                            cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    deadline = time.monotonic() + 30
    seen = []
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        seen.append(line)
        if "Waiting for connection" in line or not line:
            break
    assert any("Waiting for connection" in s for s in seen), "".join(seen)
    return proc


def wait_for(m, predicate, timeout_s: float, what: str, kind: str | None = None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=kind, blocking=True, timeout=1)
        if msg is not None and predicate(msg):
            return msg
    raise AssertionError(f"ArduCopter: no {what} within {timeout_s:g} s")


def test_arducopter_takes_off_holds_and_lands_our_vehicle(tmp_path: Path) -> None:
    fleet = subprocess.Popen([*sitl_command("--hil", "ardupilot", "--count", "1"), "--first-instance", str(INSTANCE)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    from mavfleet.logs.geodesy import PX4_DEFAULT_HOME

    ap = arducopter(tmp_path, INSTANCE, PX4_DEFAULT_HOME.astuple(), sysid=INSTANCE + 1)
    m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5760 + 10 * INSTANCE}", source_system=245)
    try:
        hb = m.wait_heartbeat(timeout=60)
        assert hb is not None and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        sysid = m.target_system
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                100_000, 0, 0, 0, 0, 0)  # fmt: skip
        deadline, guided = time.monotonic() + 120, False
        while not guided and time.monotonic() < deadline:  # refused until the EKF has a position, reset at boot's end
            m.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                    CopterMode.GUIDED, 0, 0, 0, 0, 0)  # fmt: skip
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            guided = hb is not None and hb.custom_mode == CopterMode.GUIDED
            time.sleep(1.0)
        assert guided, "ArduCopter never took GUIDED on our physics"
        deadline, armed = time.monotonic() + 60, False
        while not armed and time.monotonic() < deadline:
            m.mav.command_long_send(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = wait_for(m, lambda a: a.command == M.MAV_CMD_COMPONENT_ARM_DISARM, 5, "arming ACK", "COMMAND_ACK")
            armed = ack.result == M.MAV_RESULT_ACCEPTED
            time.sleep(1.0)
        assert armed, "ArduCopter refused to arm"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, 5.0)
        wait_for(m, lambda p: p.z < -4.7, 30, "climb to 5 m", "LOCAL_POSITION_NED")
        start = wait_for(m, lambda p: True, 5, "position", "LOCAL_POSITION_NED")
        deadline, worst = time.monotonic() + 10, 0.0
        while time.monotonic() < deadline:  # the hold: within 0.5 m of where the climb ended
            p = wait_for(m, lambda p: True, 5, "position", "LOCAL_POSITION_NED")
            worst = max(worst, math.dist((p.x, p.y, p.z), (start.x, start.y, start.z)))
        assert worst < 0.5, f"held within {worst:.2f} m"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                CopterMode.LAND, 0, 0, 0, 0, 0)  # fmt: skip
        wait_for(m, lambda h: h.get_srcSystem() == sysid and not h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60,
                 "landing and disarm", "HEARTBEAT")  # fmt: skip
    finally:
        m.close()
        ap.terminate()
        fleet.terminate()
        ap.communicate(timeout=30)
        fleet_out, _ = fleet.communicate(timeout=30)
    assert f"vehicle {INSTANCE + 1}: JSON port: ArduPilot connected" in fleet_out, fleet_out
    assert "dropped" not in fleet_out and "ArduPilot lost" not in fleet_out, fleet_out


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
            c.terminate()
            c.communicate(timeout=30)
    with capsys.disabled():
        print("\n" + format_table(result))  # Table 2, ArduCopter flying both vehicles
    assert "landed and disarmed" in result.log[-1], result.log[-5:]
    v1, v2 = result.followers
    assert v2.whole.rms_x_m < 1.0 and v2.whole.rms_y_m < 1.0, v2.whole  # a formation, however ArduCopter flies it
