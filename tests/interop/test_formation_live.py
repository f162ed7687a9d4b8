"""The formation daemon against a live `mavfleet sitl` fleet over UDP: one daemon, one process per agent,
a vehicle that does not answer. Errors come from the fleet's recorded ground truth."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.tools.formation_run import errors_from_logs, figures_from_logs
from mavfleet.tools.scenario import bundled_scenarios, load_scenario
from tests.interop.conftest import fleet_process
from tests.strict import run_lockstep

SHORT = Path(__file__).parents[1] / "scenarios" / "short.toml"
BOX4 = Path(__file__).parents[1] / "scenarios" / "box4.toml"
PAPER = bundled_scenarios()["paper"]  # the installed, shipped file
SPEED = 4.0
# each test's fleet and daemon on instances of their own (vehicle k is instance FIRST + k - 1), clear of a user's
# PX4 SITL or fleet on 14540..: the daemon is given the fleet's --first-instance
FIRST = 138


def daemon(*args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "mavfleet.tools.cli", "formation", *args]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


def finish(proc: subprocess.Popen, timeout_s: float) -> str:
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f"daemon did not finish in {timeout_s:.0f} s:\n{out}") from None
    assert proc.returncode == 0, out
    return out


def test_one_daemon_flies_the_live_fleet(tmp_path: Path) -> None:
    scenario = load_scenario(SHORT)
    first = ("--first-instance", str(FIRST))
    with fleet_process(
        tmp_path, "--scenario", str(SHORT), *first, "--record", str(tmp_path / "fleet.mcap"), speed=SPEED
    ):
        out = finish(daemon(str(SHORT), *first, "--record", str(tmp_path / "formation.mcap")), 60)
    assert f"vehicle 1 (udpin://0.0.0.0:{14540 + FIRST}): connected" in out
    assert "all 2 vehicles ready, mission starts" in out
    assert "vehicle 2: landed and disarmed" in out and "vehicle 1: landed and disarmed" in out
    v2 = errors_from_logs(scenario, tmp_path / "fleet.mcap", tmp_path / "formation.mcap")[1]
    assert v2.whole.rms_x_m < 0.06 and v2.whole.rms_y_m < 0.06, v2.whole
    assert v2.whole.max_x_m < 0.25 and v2.whole.max_y_m < 0.25, v2.whole
    table = subprocess.run(
        [sys.executable, "-m", "mavfleet.tools.cli", "logs", "analyze", str(SHORT),
         "--fleet", str(tmp_path / "fleet.mcap"), "--formation", str(tmp_path / "formation.mcap")],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert f"{v2.whole.rms_x_m:7.3f}" in table.splitlines()[2]  # the V2 row of Table 2


def mixed_box(tmp_path: Path) -> Path:
    """box4 with V3 flying the README's law and V4 following V2 (d = 3 m north) instead of its slot_m."""
    text = BOX4.read_text()
    text = text.replace("id = 3\n", 'id = 3\nlaw = "mavfleet.tools.examples.slot_law:SlotLaw"\n', 1)
    text = text.replace("id = 4\nslot_m = [-1.5, 1.5]\n", "id = 4\nleader = 2\noffset_m = [3.0, 0.0]\n", 1)
    path = tmp_path / "box4_mixed.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_agents_in_two_processes_exchange_plans_over_udp_whatever_law_each_flies(tmp_path: Path) -> None:
    """Vehicles 1 and 2 fly the ND-MPC in one process; in another, vehicle 3 flies the README's law on its
    own clock (it joins the mission from vehicle 1's messages) and vehicle 4 the ND-MPC behind vehicle 2,
    whose plans come over UDP."""
    box = str(mixed_box(tmp_path))
    first = ("--first-instance", str(FIRST + 2))
    with fleet_process(tmp_path, "--scenario", box, *first, "--record", str(tmp_path / "fleet.mcap"), speed=SPEED):
        back = daemon(box, *first, "--agents", "3,4", "--plan-port", "14950")
        time.sleep(0.5)
        front = daemon(box, *first, "--agents", "1,2", "--plan-port", "14950", "--record", str(tmp_path / "f.mcap"))
        out_front, out_back = finish(front, 90), finish(back, 90)
    assert "vehicle 1: all 4 vehicles ready, mission starts" in out_front
    rest = out_front.replace("all 4 vehicles", "")
    assert "vehicle 3" not in rest and "vehicle 4" not in rest  # the other process flies them
    assert "vehicle 3: landed and disarmed" in out_back and "vehicle 4: landed and disarmed" in out_back
    found = figures_from_logs(load_scenario(box), tmp_path / "fleet.mcap", tmp_path / "f.mcap")
    v4 = next(row for row in found.followers if row.vehicle == 4)  # against V2, over UDP
    assert v4.whole.rms_x_m < 0.08 and v4.whole.rms_y_m < 0.08, v4.whole
    for row in found.slots:  # in lockstep: 0.02-0.03 m RMS for the ND-MPC, 0.1-0.15 m for the README's law
        assert row.whole.rms_x_m < 0.25 and row.whole.rms_y_m < 0.25, (row.vehicle, row.whole)
    assert found.separation.distance_m > 2.0


def test_a_daemon_that_loses_its_vehicles_mid_mission_says_which_and_exits_1(tmp_path: Path) -> None:
    """The fleet stops once the mission has started: every vehicle falls silent, each is named lost, and the
    daemon's exit status says the formation did not fly to its end (a script must not read it as a success)."""
    first = ("--first-instance", str(FIRST + 6))
    with fleet_process(tmp_path, "--scenario", str(SHORT), *first, speed=SPEED):
        proc = daemon(str(SHORT), *first)
        said = []
        for line in proc.stdout:
            said.append(line)
            if "mission starts" in line:
                break
        else:
            raise AssertionError("".join(said))
    out, _ = proc.communicate(timeout=30)
    out = "".join(said) + out
    assert proc.returncode == 1, out
    assert f"vehicle 1 (udpin://0.0.0.0:{14540 + FIRST + 6}): lost, no telemetry for 1 s" in out, out
    assert "mavfleet formation: 2 of 2 vehicles lost during the flight (1, 2): exit 1" in out, out


@pytest.mark.slow
def test_vehicles_whose_clocks_started_apart_fly_the_formation_in_step(tmp_path: Path) -> None:
    """Each vehicle counts its time from its own boot, as real PX4 vehicles do: V2's fleet starts 3 s before
    V1's, so V2's clock is 3 s ahead. The daemon must not compare the two clocks (V2 would fly V1's plan as if
    it were 3 s old, some 6 m off at the transit's 1 m/s)."""
    scenario = load_scenario(SHORT)
    origin = scenario.formation.origin
    v2_home = LocalTangentPlane(origin).to_geodetic(-2.0, -2.0, 0.0)
    home = ",".join(f"{c:.7f}" for c in v2_home.astuple())
    first = FIRST + 8
    with fleet_process(
        tmp_path / "v2", "--count", "1", "--first-instance", str(first + 1), "--home", home, speed=SPEED
    ):
        time.sleep(3.0)
        v1_home = ",".join(f"{c:.7f}" for c in origin.astuple())
        with fleet_process(tmp_path / "v1", "--count", "1", "--first-instance", str(first), "--home", v1_home,
                           speed=SPEED):  # fmt: skip
            out = finish(daemon(str(SHORT), "--first-instance", str(first)), 90)
    line = next(x for x in out.splitlines() if x.startswith("vehicle 2: ") and "error on the estimates" in x)
    ex, ey = (float(v) for v in re.findall(r"[xy] (\d+\.\d+)", line))
    assert ex < 0.3 and ey < 0.3, out  # with its clock compared to V1's: 1.4 m along x, then it landed early


def test_a_daemon_pointed_at_another_fleets_instances_says_which_first_instance_to_give(tmp_path: Path) -> None:
    """The fleet serves the scenario as instances FIRST and FIRST + 1 (sysids FIRST + 1, FIRST + 2); a daemon given
    their ports but not the fleet's --first-instance waits for sysids 1 and 2, and must say what it hears instead."""
    urls = f"udpin://127.0.0.1:{14540 + FIRST},udpin://127.0.0.1:{14541 + FIRST}"
    with fleet_process(tmp_path, "--scenario", str(SHORT), "--first-instance", str(FIRST), speed=SPEED):
        proc = daemon(str(SHORT), "--vehicles", urls, "--connect-timeout", "3")
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2, out
    assert (
        f"vehicle 1 (udpin://127.0.0.1:{14540 + FIRST}): no answer within 3 s (missing HEARTBEAT, "
        f"GPS_GLOBAL_ORIGIN, LOCAL_POSITION_NED); heartbeats arrive there from sysid {FIRST + 1}, not from sysid "
        f"1: a fleet started with --first-instance {FIRST}? give the daemon the same option"
    ) in out, out


def test_a_vehicle_that_does_not_answer_is_named(tmp_path: Path) -> None:
    t0 = time.monotonic()
    urls = "udpin://127.0.0.1:15998,udpin://127.0.0.1:15999"
    proc = daemon(str(SHORT), "--vehicles", urls, "--connect-timeout", "2")
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2, out
    assert "vehicle 1 (udpin://127.0.0.1:15998): no answer within 2 s (missing HEARTBEAT" in out
    assert 2 <= time.monotonic() - t0 < 12
    bad = daemon(str(SHORT), "--vehicles", urls, "--connect-timeout", "nan")
    out, _ = bad.communicate(timeout=30)
    assert bad.returncode == 2 and "--connect-timeout nan: must be a positive number of seconds" in out, out


@pytest.mark.slow
def test_paper_mission_live_within_20_percent_of_lockstep(tmp_path: Path) -> None:
    scenario = load_scenario(PAPER)
    lock = run_lockstep(scenario).followers[1].whole
    first = ("--first-instance", str(FIRST + 10))
    with fleet_process(
        tmp_path, "--scenario", str(PAPER), *first, "--record", str(tmp_path / "fleet.mcap"), speed=SPEED
    ):
        finish(daemon(str(PAPER), *first, "--record", str(tmp_path / "formation.mcap")), 200 / SPEED + 60)
    live = errors_from_logs(scenario, tmp_path / "fleet.mcap", tmp_path / "formation.mcap")[1].whole
    print(f"lockstep {lock}\nlive     {live}")
    for a, b in ((live.rms_x_m, lock.rms_x_m), (live.rms_y_m, lock.rms_y_m)):
        assert abs(a - b) <= 0.2 * b, (live, lock)


def test_a_live_fleet_builds_the_scenarios_vehicles(tmp_path: Path) -> None:
    """`mavfleet sitl --scenario` honours the per-vehicle keys: V2 of paper_disturbed is a quad_250."""
    disturbed = bundled_scenarios()["paper_disturbed"]
    with fleet_process(tmp_path, "--scenario", str(disturbed), "--first-instance", str(FIRST + 10), speed=1.0) as fleet:
        table = fleet.output()
    assert "2 x quad_250/quad_x" in table, table
    rows = [
        line.split() for line in table.splitlines() if line.strip().startswith((f"{FIRST + 10} ", f"{FIRST + 11} "))
    ]
    assert [r[-1] for r in rows] == ["quad_x", "quad_250"], table
