"""The world: actors with collision shapes, contacts resolved on real JSBSim vehicles, crashes, the scene in the log."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from mavfleet.autopilot import FlightMode
from mavfleet.logs.geodesy import PX4_DEFAULT_HOME
from mavfleet.logs.reader import read_messages
from mavfleet.logs.recorder import McapRecorder
from mavfleet.logs.schemas import WORLD_SCENE_TOPIC
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.world import ContactParams, Shape, World, parse_actor, parse_world
from mavfleet.sitl.world.actors import BodyState
from mavfleet.sitl.world.world import Body, contact_force
from mavfleet.tools.scenario import ScenarioError, bundled_scenarios, parse_scenario
from tests.strict import run_lockstep


def hovering(height_m: float = 2.0, seed: int = 1) -> SimVehicle:
    v = SimVehicle("quad_x", seed=seed, trace=False)
    v.wait_ready()
    v.arm()
    v.takeoff(height_m)
    v.run_until(lambda: v.mode is FlightMode.AUTO_LOITER, timeout_s=30.0)
    v.run(3.0)
    return v


def fly(world: World, v: SimVehicle, seconds: float, velocity=None) -> None:
    for k in range(round(seconds * 250)):
        world.step(v.sim.time_us)
        if velocity is not None and k % 5 == 0:
            v.set_velocity_ned(*velocity)
        v.tick()


def wall(x_m: float = 3.0) -> World:
    actor = parse_actor({"name": "wall", "shape": "box", "size_m": [0.4, 6.0, 8.0], "position_ned_m": [x_m, 0.0, -3.0]},
                        "actor[0].")  # fmt: skip
    return World([actor], PX4_DEFAULT_HOME, ground_down_m=0.1)


def test_fcl_penetration_matches_the_closed_form_for_a_sphere_and_a_box() -> None:
    sphere, box = Body("s", Shape("ellipsoid", (0.4, 0.4, 0.4))), Body("b", Shape.box(1.0, 1.0, 4.0))
    import fcl

    for x in (0.2, 0.46, 0.72):
        sphere.place(BodyState(np.zeros(3), np.zeros(3), np.eye(3)))
        box.place(BodyState(np.array([x, 0.0, 0.0]), np.zeros(3), np.eye(3)))
        result = fcl.CollisionResult()
        assert fcl.collide(sphere.fcl, box.fcl, fcl.CollisionRequest(num_max_contacts=1, enable_contact=True), result)
        c = result.contacts[0]
        assert c.penetration_depth == pytest.approx(0.4 + 0.5 - x, abs=1e-6)  # the exact overlap along x
        assert np.allclose(c.normal, [1.0, 0.0, 0.0], atol=1e-6)  # from the first body to the second


def test_the_contact_force_pushes_apart_damps_and_rubs_within_coulombs_limit() -> None:
    p = ContactParams(stiffness_n_m=1000.0, damping_n_s_m=50.0, friction=0.5)
    n = np.array([1.0, 0.0, 0.0])
    f, closing = contact_force(0.01, n, np.array([0.2, 3.0, 0.0]), p.stiffness_n_m, p.damping_n_s_m, p.friction)
    assert closing == pytest.approx(0.2)
    assert f[0] == pytest.approx(-(1000.0 * 0.01 + 50.0 * 0.2))  # spring plus damper, pushing A back
    assert f[1] == pytest.approx(-0.5 * 20.0)  # sliding fast: Coulomb's limit, against the slide
    f, _ = contact_force(0.01, n, np.array([-1.0, 0.0, 0.0]), p.stiffness_n_m, p.damping_n_s_m, p.friction)
    assert not f.any()  # separating faster than the spring pushes: no pull


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"shape": "cone", "position_ned_m": [0, 0, 0]}, r"actor\[0\].shape = 'cone': must be one of box"),
        ({"shape": "box", "position_ned_m": [0, 0, 0]}, r"actor\[0\].size_m: missing"),
        ({"shape": "box", "size_m": [1, 0, 1], "position_ned_m": [0, 0, 0]}, r"actor\[0\].size_m = \[1, 0, 1\]"),
        ({"shape": "capsule", "radius_m": -1, "length_m": 2, "position_ned_m": [0, 0, 0]}, r"radius_m = -1"),
        ({"shape": "box", "size_m": [1, 1, 1], "radii_m": [1, 1, 1], "position_ned_m": [0, 0, 0]},
         r"actor\[0\].radii_m: not a dimension of a box"),
        ({"shape": "box", "size_m": [1, 1, 1]}, r"actor\[0\].position_ned_m: missing"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, "x"]}, r"position_ned_m = \[0, 0, 'x'\]"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, 0], "kind": "floating"}, r"kind = 'floating'"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, 0], "kind": "dynamic"}, r"mass_kg: missing"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, 0], "kind": "kinematic"},
         r"needs one of waypoints or velocity_ned_m_s"),
        ({"shape": "box", "size_m": [1, 1, 1], "kind": "kinematic", "waypoints": [
            {"t_s": 5.0, "position_ned_m": [0, 0, 0]}, {"t_s": 1.0, "position_ned_m": [1, 0, 0]}]},
         r"waypoints\[1\].t_s = 1: must come after"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, 0], "mass_kg": 2.0}, r"only a dynamic actor"),
        ({"shape": "box", "size_m": [1, 1, 1], "position_ned_m": [0, 0, 0], "colour": [1, 0, 0, 1]},
         r"actor\[0\].colour: unknown key"),
    ],
)  # fmt: skip
def test_bad_actors_are_refused_naming_the_key(table: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        parse_actor(table, "actor[0].")


def test_bad_world_tables_in_a_scenario_name_the_file_and_key() -> None:
    data = tomllib.loads(bundled_scenarios()["obstacles"].read_text())
    data["world"]["crash_speed_m_s"] = -1.0
    with pytest.raises(ScenarioError, match=r"bad.toml: world.crash_speed_m_s = -1.0: must be a number > 0"):
        parse_scenario(data, "bad.toml")
    data = tomllib.loads(bundled_scenarios()["obstacles"].read_text())
    data["actor"][1]["name"] = "pillar"
    with pytest.raises(ScenarioError, match=r"actor\[1\].name = 'pillar': another actor has that name"):
        parse_scenario(data, "bad.toml")
    with pytest.raises(ValueError, match=r"world.stiffness: unknown key"):
        parse_world([], {"stiffness": 1.0}, PX4_DEFAULT_HOME)


def test_a_vehicle_pressed_against_a_wall_is_held_off_it_and_does_not_crash() -> None:
    v = hovering()
    world = wall()
    world.add_vehicle(1, v.sim, v.crash)
    fly(world, v, 12.0, velocity=(0.3, 0.0, 0.0))  # slower than the crash speed, and on against the wall
    face = 3.0 - 0.2
    north = v.truth_local()[0]
    assert world.events and not world.events[0].crash and world.events[0].other == "wall"
    assert face - 0.345 - 0.02 < north < face - 0.345 + 0.01, north  # the ellipsoid's nose at the face, 1 cm deep
    assert v.armed and v.mode is FlightMode.OFFBOARD and abs(v.truth_local()[2] + 2.0) < 0.3


def test_a_vehicle_flown_into_a_wall_crashes_its_motors_stop_and_it_falls() -> None:
    v = hovering()
    world = wall()
    world.add_vehicle(1, v.sim, v.crash)
    fly(world, v, 12.0, velocity=(1.5, 0.0, 0.0))
    assert [e.crash for e in world.events][:1] == [True] and world.events[0].closing_m_s > 0.8
    texts = [e.text for e in v.autopilot.commander.events]
    assert any(t.startswith("Critical failure detected: crash (impact with wall") for t in texts), texts
    assert not v.armed and v.sim.truth().on_ground
    assert max(v.sim.truth().rotor_rpm) < 100  # the motors stopped


@pytest.mark.slow
def test_a_dynamic_box_is_pushed_by_a_vehicle_and_rests_on_the_ground() -> None:
    v = hovering(0.6)
    box = parse_actor({"name": "crate", "shape": "box", "size_m": [0.6, 0.6, 1.2], "position_ned_m": [3.0, 0.0, -0.55],
                       "kind": "dynamic", "mass_kg": 1.0}, "actor[0].")  # fmt: skip
    world = World([box], PX4_DEFAULT_HOME, ground_down_m=0.1)
    world.add_vehicle(1, v.sim, v.crash)
    fly(world, v, 1.0)
    crate = world.actors[0]
    assert crate.state.position[2] == pytest.approx(0.1 - 0.6, abs=0.01)  # fell 5 cm and rests on its corners
    fly(world, v, 20.0, velocity=(0.5, 0.0, 0.0))
    assert world.events and not world.events[0].crash
    assert crate.state.position[0] > 3.3  # pushed north
    fly(world, v, 5.0, velocity=(-0.5, 0.0, 0.0))  # the vehicle backs off: the crate stops and sits
    speed = float(np.linalg.norm(crate.state.velocity))
    assert speed < 0.02 and crate.state.position[2] == pytest.approx(0.1 - 0.6, abs=0.01)
    tilt = math.degrees(math.acos(min(1.0, abs(crate.state.rotation[2, 2]))))
    assert tilt < 2.0  # still on its face


@pytest.mark.slow  # 24 s on 2 cores; the contact events and a crash are also checked by the faster tests above
def test_the_misconfigured_follower_hits_the_pillar_and_the_rest_of_the_fleet_lands(tmp_path) -> None:
    data = tomllib.loads(bundled_scenarios()["obstacles"].read_text())
    data["vehicle"][1]["offset_m"] = [2.0, 4.0]  # d wrong by 2 m east: V2's slot runs through the pillar
    data["vehicle"][1]["start_ned_m"] = [-2.0, -4.0]
    scenario = parse_scenario(data, "obstacles_wrong.toml")
    path = tmp_path / "crash.mcap"
    recorder = McapRecorder(path, frame_origin=scenario.formation.origin)
    try:
        result = run_lockstep(scenario, recorder)
    finally:
        recorder.close()
    log = "\n".join(result.log)
    assert "vehicle 2: disarmed during the mission (Critical failure detected: crash (impact with pillar" in log
    assert "vehicle 1: landed and disarmed" in log and result.followers[0].whole.rms_x_m < 0.05
    events = [m.json() for m in read_messages(path) if m.topic == "/vehicle2/events"]
    assert any(e["message"].startswith("World: contact with pillar at") and "(crash)" in e["message"] for e in events)
    assert any(e["message"].startswith("Critical failure detected: crash") for e in events)
    scenes = [m.json() for m in read_messages(path) if m.topic == WORLD_SCENE_TOPIC]
    first = {e["id"]: e for e in scenes[0]["entities"]}
    assert set(first) == {"pillar", "sliding box"}
    assert len(first["pillar"]["cylinders"]) == 1 and len(first["pillar"]["spheres"]) == 2
    assert first["sliding box"]["cubes"][0]["size"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    moved = [e["cubes"][0]["pose"]["position"]["x"] for s in scenes for e in s["entities"] if e["id"] == "sliding box"]
    assert len(moved) > 100 and max(moved) > 14.0  # the box's pose over time, at 10 Hz


@pytest.mark.slow
def test_obstacles_without_contact_fly_the_paper_mission_bit_for_bit(paper_run) -> None:
    """The world costs nothing to a flight it does not touch: the same message stream as paper.toml."""
    from mavfleet.tools.scenario import load_scenario

    with_world = run_lockstep(load_scenario("obstacles"))
    assert with_world.stream_sha256 == paper_run.stream_sha256
