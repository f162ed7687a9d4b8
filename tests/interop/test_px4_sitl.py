"""A real PX4 SITL flies a mavfleet vehicle over the gray-box port (PX4's simulator protocol), for users who
have built PX4: `PX4_SITL_BIN=/path/to/PX4-Autopilot/build/px4_sitl_default/bin/px4 python -m pytest
tests/interop/test_px4_sitl.py`. Skipped without it (no PX4 binary ships with mavfleet or is built by it).

PX4 instance 7 connects to TCP 4567, where `mavfleet sitl --hil --first-instance 7` listens, and sends its
MAVLink API to UDP 14547 (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink); none_iris is PX4's model for a
simulator of its own choosing.
"""

from __future__ import annotations

import math
import os
import subprocess
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from tests.interop.conftest import mavutil_connection, sitl_command

PX4 = os.environ.get("PX4_SITL_BIN")
INSTANCE = 7  # clear of a PX4 SITL a developer runs as instance 0 and of the other tests' ports
pytestmark = pytest.mark.skipif(not PX4 or not Path(PX4).is_file(),
                                reason="set PX4_SITL_BIN to a built PX4 SITL binary (bin/px4) to run it")  # fmt: skip


def test_px4_sitl_arms_takes_off_and_lands_our_vehicle(tmp_path: Path) -> None:
    fleet = subprocess.Popen([*sitl_command("--hil", "--count", "1"),
                              "--first-instance", str(INSTANCE)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    env = {**os.environ, "PX4_SIM_MODEL": "none_iris", "PX4_SYS_AUTOSTART": "10016"}
    px4 = subprocess.Popen([PX4, "-i", str(INSTANCE), "-d", "-w", str(tmp_path)], cwd=tmp_path, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    m = mavutil_connection(f"udpin:127.0.0.1:{14540 + INSTANCE}")
    try:
        assert m.wait_heartbeat(timeout=60) is not None, "PX4 sent no HEARTBEAT"
        sysid = m.target_system
        deadline = time.monotonic() + 90
        armed = False
        while not armed and time.monotonic() < deadline:  # PX4 refuses until its estimator is ready
            m.mav.command_long_send(sysid, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
            armed = ack is not None and ack.command == M.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == 0
            time.sleep(1.0)
        assert armed, "PX4 never armed on our sensors"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        top = 0.0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            pos = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2)
            if pos is not None:
                top = max(top, -pos.z)
        assert top > 2.0, f"climbed {top:.1f} m (PX4's takeoff: MIS_TAKEOFF_ALT 2.5 m)"
        m.mav.command_long_send(sysid, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=2)
            if hb is not None and hb.get_srcSystem() == sysid and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                break
        else:
            raise AssertionError("PX4 did not land and disarm")
    finally:
        m.close()
        px4.terminate()
        fleet.terminate()
        px4_out, _ = px4.communicate(timeout=30)
        fleet_out, _ = fleet.communicate(timeout=30)
    assert "poll timeout" not in px4_out, px4_out[-3000:]  # our first frames come as PX4's simulators send them
    assert "timestamp error" not in px4_out, px4_out[-3000:]
    assert f"vehicle {INSTANCE + 1}: Simulator: controller" in fleet_out and "controller lost" not in fleet_out
