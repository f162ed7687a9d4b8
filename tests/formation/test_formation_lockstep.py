"""Formation flights in lockstep: real JSBSim vehicles, their MAVLink endpoints, the daemon and CasADi solves,
joined by in-memory links carrying MAVLink bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavfleet.tools.formation_run import format_table
from mavfleet.tools.scenario import load_scenario
from tests.strict import run_lockstep

HERE = Path(__file__).parents[1] / "scenarios"


@pytest.fixture(scope="module")
def short_run():
    return run_lockstep(load_scenario(HERE / "short.toml"))


def test_two_vehicles_keep_formation_through_takeoff_transit_and_landing(short_run) -> None:
    v2 = short_run.followers[1]
    assert v2.vehicle == 2 and v2.leader == 1
    assert v2.whole.rms_x_m < 0.05 and v2.whole.rms_y_m < 0.05, format_table(short_run)
    assert v2.whole.max_x_m < 0.2 and v2.whole.max_y_m < 0.2, format_table(short_run)
    assert any("vehicle 2: landed and disarmed" in line for line in short_run.log)
    assert short_run.solver_failures == 0
    table = format_table(short_run)
    assert "V2     V1" in table and "max|err x|" in table


def test_every_solved_plan_respects_the_bounds(short_run) -> None:
    mpc = short_run.scenario.formation.law.settings
    ticks = [t for t in short_run.ticks if t.vehicle == 2 and t.status & 2]
    v = np.array([t.command_ne_m_s for t in ticks])
    assert len(v) > 150
    assert np.abs(v).max() <= mpc.v_max_m_s + 1e-6  # eq. (16)
    assert np.abs(np.diff(v, axis=0)).max() <= mpc.a_max_m_s2 * mpc.ts_s + 1e-6  # eq. (17)


def test_same_seed_same_message_stream_other_seed_differs(short_run) -> None:
    again = run_lockstep(load_scenario(HERE / "short.toml"))
    assert again.stream_sha256 == short_run.stream_sha256
    other = run_lockstep(load_scenario(HERE / "short.toml", ["sim.seed=2"]))
    assert other.stream_sha256 != short_run.stream_sha256


def test_four_vehicles_in_a_vee() -> None:
    result = run_lockstep(load_scenario(HERE / "vee.toml"))
    rows = {f.vehicle: f for f in result.followers}
    assert [rows[i].leader for i in (2, 3, 4)] == [1, 1, 2]
    for i in (2, 3, 4):
        assert rows[i].whole.rms_x_m < 0.06 and rows[i].whole.rms_y_m < 0.06, format_table(result)
    assert sum("landed and disarmed" in line for line in result.log) == 4


def test_followers_hold_when_their_leader_is_lost() -> None:
    cut: dict[str, float] = {}

    def cut_vehicle_1(now_s: float, clients, daemon) -> None:
        if now_s > 25.0 and not cut:  # mission time ~12 s: mid-transit
            cut["mission_s"] = now_s - daemon.runners[0].t0_ms / 1000
            clients[1].link.receive = list  # the daemon hears nothing more from vehicle 1

    result = run_lockstep(load_scenario(HERE / "short.toml"), fault=cut_vehicle_1)
    assert any("vehicle 1 (memory://vehicle1): lost" in line for line in result.log), result.log
    assert any("vehicle 2: leader 1 lost, holding position" in line for line in result.log), result.log
    assert any("vehicle 2: landed and disarmed" in line for line in result.log)
    # from ground truth: once it has stopped (the leader is declared lost after 1 s), V2 stays where it held
    t, v2 = result.t_s, result.tracks[2][:, :2]
    before = (t > cut["mission_s"] - 3.0) & (t < cut["mission_s"])
    assert np.linalg.norm(v2[before][-1] - v2[before][0]) > 1.0  # it was moving before the cut
    held = v2[t > cut["mission_s"] + 4.0]
    assert len(held) > 100
    drift = np.linalg.norm(held - held[0], axis=1).max()
    assert drift < 0.25, f"V2 drifted {drift:.2f} m while holding"


def test_a_solver_failure_is_logged_with_its_tick_and_the_flight_goes_on() -> None:
    def corrupt_previous_move(now_s: float, clients, daemon) -> None:
        law = daemon.runners[1].law
        if law.ticks in (100, 101, 102):  # a previous move far outside eq. (16): the QP has no solution
            law.u_prev = np.array([5.0, 5.0])

    result = run_lockstep(load_scenario(HERE / "short.toml"), fault=corrupt_previous_move)
    failed = [line for line in result.log if "solver failed, flying the shifted previous plan" in line]
    assert len(failed) == 3 and "vehicle 2: tick 101 (mission" in failed[0], failed
    assert result.solver_failures == 3
    assert result.followers[1].whole.rms_x_m < 0.06
    assert any("vehicle 2: landed and disarmed" in line for line in result.log)


def test_unicycle_model_flies_the_same_scenario() -> None:
    result = run_lockstep(load_scenario(HERE / "short.toml", ['mpc.model="unicycle"']))
    v2 = result.followers[1]
    assert result.solver_failures == 0
    assert v2.whole.rms_x_m < 0.06 and v2.whole.rms_y_m < 0.06, format_table(result)
    assert any("vehicle 2: landed and disarmed" in line for line in result.log)


def test_mavfleet_run_prints_table_2_and_records_the_flight(tmp_path: Path) -> None:
    import subprocess
    import sys

    from mavfleet.logs import read_messages

    log = tmp_path / "run.mcap"
    out = subprocess.run(
        [sys.executable, "-m", "mavfleet.tools.cli", "run", str(HERE / "short.toml"), "--record", str(log), "--quiet"],
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "max|err x|" in out and "     V2     V1" in out and "message stream sha256" in out
    topics = {m.topic for m in read_messages(log)}
    assert {"/formation/vehicle1", "/formation/vehicle2", "/vehicle1/state", "/vehicle2/state"} <= topics
    assert "/vehicle2/mavlink/api/in" in topics and "/vehicle2/mavlink/api/out" in topics
    ticks = [m.json() for m in read_messages(log) if m.topic == "/formation/vehicle2"]
    assert ticks and all(t["time_us"] > 0 for t in ticks)


def test_bad_scenario_is_refused_before_anything_flies(tmp_path: Path) -> None:
    import subprocess
    import sys

    bad = tmp_path / "bad.toml"
    bad.write_text((HERE / "short.toml").read_text().replace("leader = 1", "leader = 2"))
    done = subprocess.run([sys.executable, "-m", "mavfleet.tools.cli", "run", str(bad)], capture_output=True, text=True)
    assert done.returncode == 2
    assert "bad.toml: vehicle 2: leader = 2: a vehicle cannot lead itself" in done.stderr


@pytest.mark.slow
def test_a_vehicle_slow_to_report_its_origin_is_waited_for_and_asked_again() -> None:
    hidden = {"until_s": 16.0, "dropped": 0}

    def hide_origin(now_s: float, clients, daemon) -> None:
        link = clients[2].link
        if getattr(link, "filtered", False):
            return
        receive = link.receive

        def without_origin() -> list[bytes]:
            frames = receive()
            if clients[2].heartbeat_at_s > hidden["until_s"]:
                return frames
            kept = [f for f in frames if int.from_bytes(f[7:10], "little") != 49]  # GPS_GLOBAL_ORIGIN
            hidden["dropped"] += len(frames) - len(kept)
            return kept

        link.receive, link.filtered = without_origin, True

    result = run_lockstep(load_scenario(HERE / "short.toml"), fault=hide_origin)
    assert hidden["dropped"] >= 2  # streamed (0.2 Hz) and answered (REQUEST_MESSAGE) origins were hidden
    assert any("vehicle 2 (memory://vehicle2): answers, waiting for GPS_GLOBAL_ORIGIN" in x for x in result.log)
    assert any("vehicle 2: landed and disarmed" in line for line in result.log)


def test_the_daemon_stops_the_streams_it_does_not_read() -> None:
    """PX4's onboard set streams 25 messages on the daemon's link; once connected, the daemon asks for the
    three it reads and stops the rest, which then no longer come (the events are no stream, and still come)."""
    skipped: dict[float, list[int]] = {}

    def watch(now_s: float, clients, daemon) -> None:
        for at in (2.0, 15.0, 25.0):
            if now_s >= at and at not in skipped:
                skipped[at] = [c.skipped for c in clients.values()]

    run_lockstep(load_scenario(HERE / "short.toml"), fault=watch)
    assert all(n > 100 for n in skipped[2.0]), skipped  # before the daemon connects: PX4's whole onboard set
    # after: what is no stream, CURRENT_EVENT_SEQUENCE every 3 s and an event or two (some 2600 came before)
    assert all(b - a <= 10 for a, b in zip(skipped[15.0], skipped[25.0], strict=True)), skipped
