"""Scenario files: the bundled paper mission parses; bad ones are refused naming the key, before anything flies."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from mavfleet.tools.scenario import ScenarioError, bundled_scenarios, load_scenario, parse_scenario

PAPER = bundled_scenarios()["paper"]  # the installed, shipped file


def paper_data() -> dict:
    return tomllib.loads(PAPER.read_text())


def test_paper_scenario_is_the_papers_mission() -> None:
    s = load_scenario(PAPER)
    f = s.formation
    assert f.duration_s == 180.0
    assert [(v.id, v.leader, v.offset_m) for v in f.vehicles] == [(1, 0, (0.0, 0.0)), (2, 1, (2.0, 2.0))]
    m = f.law.settings
    assert (m.rho_x, m.mu, m.horizon, m.v_max_m_s) == (3.8, 0.1, 20, 3.0)
    windows = [(p.start_s, p.end_s) for p in f.reference.phases()]
    assert windows[:9] == [
        (0, 20),
        (20, 30),
        (30, 50),
        (50, 70),
        (70, 80),
        (80, 100),
        (100, 120),
        (120, 135),
        (135, 145),
    ]
    assert (160.0, 175.0) in windows
    assert s.formation.reference.sample(40.0)[0] == (10.0, 0.0, -5.0)  # halfway WP1 -> WP2 at 1 m/s
    assert load_scenario("paper").source.endswith("paper.toml")  # bundled name


def test_overrides_apply_and_are_checked() -> None:
    s = load_scenario(PAPER, ["mpc.horizon=10", "mpc.rho_x=1.5", 'formation.law="unicycle"'])
    m = s.formation.law.settings
    assert (m.horizon, m.rho_x, s.formation.law.name) == (10, 1.5, "unicycle")
    with pytest.raises(ScenarioError, match="mpc.horizon = 0: must be an integer in \\[1, 200\\]"):
        load_scenario(PAPER, ["mpc.horizon=0"])


def _refused(edit, match: str) -> None:
    data = paper_data()
    edit(data)
    with pytest.raises(ScenarioError, match=match):
        parse_scenario(data, "paper.toml")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["mpc"].update(horizn=10), r"paper.toml: mpc.horizn: unknown key"),
        (lambda d: d.update(speed=3), r"paper.toml: speed: unknown key"),
        (lambda d: d["vehicle"][1].update(leader=7), r"vehicle 2: leader = 7: no such vehicle"),
        (lambda d: d["vehicle"][0].update(leader=2), r"the tree has a cycle 1 -> 2 -> 1"),
        (lambda d: d["mpc"].update(horizon=0), r"mpc.horizon = 0: must be an integer in \[1, 200\]"),
        (lambda d: d["mpc"].update(horizon=100000000), r"mpc.horizon = 100000000: must be an integer in \[1, 200\]"),
        (lambda d: d["mpc"].update(rho_x=True), r"mpc.rho_x = True: must be a number in \[0, 1e\+06\]"),
        (lambda d: d["mpc"].update(mu="0.1"), r"mpc.mu = '0.1': must be a number"),
        (lambda d: d["sim"].update(wind_ned_m_s="abc"), r"sim.wind_ned_m_s = .*: must be three numbers"),
        (lambda d: d["sim"].update(wind_ned_m_s=[1e308, 0, 0]), r"sim.wind_ned_m_s = .*each in \[-60, 60\] m/s"),
        (lambda d: d["sim"].update(seed=True), r"sim.seed = True: must be an integer"),
        (lambda d: d["sim"].update(seed=-1), r"sim.seed = -1: must be an integer in \[0, 4294967295\]"),
        (lambda d: d["vehicle"][1].update(mass_scale=1e9), r"vehicle 2: mass_scale = 1000000000.0: must be a number"),
        (lambda d: d["vehicle"][1].update(id=1), r"vehicle\[1\].id = 1: vehicle\[0\] has that id already"),
        (
            lambda d: d.update(
                disturbance=[
                    {"vehicle": 2, "kind": "force", "start_s": 1.0, "duration_s": 1.0, "force_ned_n": [1e30, 0, 0]}
                ]
            ),
            r"disturbance \(vehicle 2\): force_ned_n = .*each in \[-1000, 1000\] N",
        ),  # fmt: skip
        (lambda d: d["daemon"].update(leader_timeout_s=-1.0), r"daemon.leader_timeout_s = -1.0: must be a number"),
        (lambda d: d["daemon"].update(leader_timeout_s="1"), r"daemon.leader_timeout_s = '1': must be a number"),
        (lambda d: d["vehicle"][1].update(mass_scale=True), r"vehicle 2: mass_scale = True: must be a number in"),
        (lambda d: d["vehicle"][0].update(id=True), r"vehicle.id = True: must be an integer sysid"),
        (lambda d: d["mpc"].update(v_max_m_s=-3.0), r"mpc.v_max_m_s = -3.0: must be a number in \(0, 50\] m/s"),
        (lambda d: d["mpc"].update(v_max_m_s=0.5), r"reference.leg\[1\]: speed 1.00 m/s exceeds mpc.v_max_m_s"),
        (lambda d: d["vehicle"][1].update(start_ned_m=[0.3, 0.2]), r"vehicle 2: start_ned_m .* infeasible start"),
        (lambda d: d["reference"]["leg"][1].update(to="WP9"), r"reference.leg\[1\].to = 'WP9': no such waypoint"),
        (lambda d: d["reference"]["leg"][2].update(depart_s=40.0), r"leg 2 departs at 40.0 s, before leg 1 arrives"),
        (lambda d: d["mpc"].update(model="bicycle"), r"mpc.model = 'bicycle'"),
        (lambda d: d["sim"].update(noise="loud"), r"sim.noise = 'loud'"),
        (lambda d: d["vehicle"][1].update(hil="table1"), r"vehicle 2: hil = 'table1': .* has no MAVLink API"),
        (lambda d: d["vehicle"][1].update(hil="gazebo"), r"vehicle 2: hil = 'gazebo': must be \"px4\""),
        (lambda d: d["vehicle"][1].update(hil="px4", hil_port=70000), r"hil_port = 70000: must be a port"),
        (lambda d: d["vehicle"][1].update(hil="px4", plugins={"attitude": "m:C"}), r"vehicle 2: plugins: an external"),
        (
            lambda d: (
                d.update(
                    disturbance=[
                        {"vehicle": 2, "kind": "force", "start_s": 1.0, "duration_s": 1.0, "force_ned_n": [1, 0, 0]}
                    ]
                )
                or d["vehicle"][1].update(hil="px4")
            ),
            r"disturbance: vehicle = 2: its flight controller is external",
        ),
    ],
)
def test_bad_scenarios_name_the_key(edit, match: str) -> None:
    _refused(edit, match)


def test_missing_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[mpc\nhorizon = 3")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(bad)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x00\xff\xfe")
    with pytest.raises(ScenarioError, match="binary.toml: not a scenario file: not UTF-8 text"):
        load_scenario(binary)
