"""Our autopilot as an external flight controller (`mavfleet autopilot`, PX4's simulator protocol over real
TCP), and lockstep scenario runs with a vehicle it flies from another process, commanded by the formation
daemon over its UDP MAVLink API as a PX4 SITL instance would be."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavfleet.autopilot.mavlink.links import TcpServerLink
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME
from mavfleet.sitl.hil import HilVehicle
from mavfleet.sitl.lockstep import LockstepFleet, LockstepVehicle
from mavfleet.sitl.quadrotor import QuadrotorSim
from mavfleet.tools.scenario import bundled_scenarios, load_scenario
from tests.strict import run_lockstep

INSTANCE = 39  # simulator port 4599, API 14579 <- 14619, GCS 18609: clear of PX4 SITL and the other tests


def autopilot(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mavfleet.tools.cli", "autopilot", "--strict-handlers",
                             "-i", str(INSTANCE), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip


def test_our_autopilot_flies_the_simulator_port_and_takes_commands_on_px4_sitls_api_port() -> None:
    link = TcpServerLink(("127.0.0.1", 0), name="hil")
    port = link._server.getsockname()[1]
    hil = HilVehicle(QuadrotorSim("quad_x", seed=4), INSTANCE + 1, link)
    api = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + INSTANCE}", source_system=245)
    proc = autopilot("--simulator", f"127.0.0.1:{port}")
    texts, acks = [], {}
    try:
        while proc.poll() is None and hil.sim.time_us < 30_000_000:
            hil.tick()
            while (m := api.recv_match(blocking=False)) is not None:
                if m.get_type() == "STATUSTEXT":
                    texts.append(m.text)
                elif m.get_type() == "COMMAND_ACK":
                    acks[m.command] = m.result
            t = hil.sim.time_us
            if t == 12_000_000:
                api.mav.command_long_send(INSTANCE + 1, 1, M_ARM, 0, 1, 0, 0, 0, 0, 0, 0)
            if t == 13_000_000:
                amsl = hil.sim.truth().alt_m + 5.0
                api.mav.command_long_send(INSTANCE + 1, 1, M_TAKEOFF, 0, 0, 0, 0, 0, float("nan"), float("nan"), amsl)
    finally:
        hil.close()  # the controller sees the simulator go and ends
        out, _ = proc.communicate(timeout=30)
        api.close()
    assert acks == {M_ARM: 0, M_TAKEOFF: 0}, (acks, texts, out)
    assert -5.3 < hil.sim.truth().position_ned_m[2] < -4.7  # the climb our autopilot flew over the port
    s = hil.stats
    assert s.steps > 7000 and s.steps <= s.controls <= s.steps + 1  # one answer per sample: lockstep
    assert hil.dropped == 0 and s.lost == 0
    assert f"connected; MAVLink as sysid {INSTANCE + 1}" in out and "0 bad frames" in out


M_ARM, M_TAKEOFF = 400, 22


# the paper's take-off, hold at WP1, transit to WP2 and its hold, then the landing: 89 s simulated, not 189
SHORT_LEGS = """leg = [
    { to = "WP1", depart_s = 0.0, arrive_s = 20.0 },
    { to = "WP2", depart_s = 30.0, arrive_s = 50.0 },
    { to = "GROUND", depart_s = 60.0, arrive_s = 75.0 },
]
end_s = 80.0
"""


def hil_scenario(tmp_path: Path, short: bool = False) -> Path:
    """The paper mission with V2 flown by an external controller on this test's ports; `short`: its first two
    legs, then the landing (SHORT_LEGS)."""
    text = bundled_scenarios()["paper"].read_text()
    marker = "start_ned_m = [-2.0, -2.0]"
    assert marker in text
    if short:
        start, end = text.index("leg = ["), text.index("end_s = 180.0")
        text = text[:start] + SHORT_LEGS + text[text.index("\n", end) + 1 :]
    port, api = 4560 + INSTANCE, 14540 + INSTANCE
    text = text.replace(marker, f'hil = "px4"\nhil_port = {port}\nurl = "udpin://127.0.0.1:{api}"\n{marker}')
    path = tmp_path / "paper_hil.toml"
    path.write_text(text)
    return path


def fly_paper_with_an_external_follower(tmp_path: Path, short: bool = False):
    proc = autopilot("--sysid", "2")
    try:
        result = run_lockstep(load_scenario(hil_scenario(tmp_path, short)))
    finally:
        out, _ = proc.communicate(timeout=30)
    return result, out


@pytest.mark.slow
def test_the_paper_missions_first_legs_with_v2_flown_from_another_process_over_the_simulator_port(
    tmp_path: Path,
) -> None:
    """Take-off, WP1, the transit to WP2 and the landing: the whole mission takes 45 s of the suite (the slow test
    below)."""
    check_follower_keeps_its_slot(*fly_paper_with_an_external_follower(tmp_path, short=True))


@pytest.mark.slow
def test_the_paper_mission_with_v2_flown_from_another_process_over_the_simulator_port(tmp_path: Path) -> None:
    check_follower_keeps_its_slot(*fly_paper_with_an_external_follower(tmp_path))


def check_follower_keeps_its_slot(result, out: str) -> None:
    v1, v2 = result.followers
    # the same autopilot as in process, but fed float32 HIL_SENSOR and degE7/mm/cm-quantised HIL_GPS, no battery:
    # the follower keeps its slot as the all-in-process run does (Table 2 of `mavfleet run paper`: RMS 0.03 m)
    assert v2.whole.rms_x_m < 0.05 and v2.whole.rms_y_m < 0.05, v2.whole
    assert v2.whole.max_x_m < 0.2 and v2.whole.max_y_m < 0.2, v2.whole
    assert v1.whole.rms_x_m < 0.05 and result.solver_failures == 0
    assert "landed and disarmed" in result.log[-1] and " 0 bad frames" in out, (result.log, out)


@pytest.mark.slow
def test_a_run_with_an_external_controller_is_reproducible(tmp_path: Path) -> None:
    """The lockstep defers each sensor sample to the next step, so what the daemon sends reaches the controller
    before the sample it answers: two runs give one message stream."""
    first, _ = fly_paper_with_an_external_follower(tmp_path)
    second, _ = fly_paper_with_an_external_follower(tmp_path)
    assert first.stream_sha256 == second.stream_sha256


def test_a_controller_that_never_connects_stops_the_run_naming_the_port() -> None:
    fleet = LockstepFleet(
        [LockstepVehicle(1, PX4_DEFAULT_HOME, 1, hil_port=4560 + INSTANCE)], hil_connect_timeout_s=0.5
    )
    t0 = time.monotonic()
    try:
        with pytest.raises(TimeoutError, match=f"vehicle 1: no flight controller .* tcp 127.0.0.1:{4560 + INSTANCE}"):
            fleet.step()
    finally:
        fleet.close()
    assert time.monotonic() - t0 < 5


def test_no_simulator_is_a_clear_error_within_the_connect_timeout() -> None:
    done = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "autopilot", "--strict-handlers",
                           "-i", str(INSTANCE),
                           "--connect-timeout", "1"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2
    assert f"error: no simulator on tcp 127.0.0.1:{4560 + INSTANCE} after 1 s" in done.stderr
    bad = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "autopilot", "--strict-handlers",
                          "-i", str(INSTANCE), "--plugin",
                          "attitude=no_such_module:Attitude"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "plug-in attitude=no_such_module:Attitude: cannot import" in bad.stderr
