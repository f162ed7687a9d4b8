"""`mavfleet sitl --scenario` with actors: the live fleet builds the world in one worker and logs its scene."""

from __future__ import annotations

import subprocess

from mavfleet.logs.reader import read_messages
from mavfleet.logs.schemas import WORLD_SCENE_TOPIC
from tests.interop.conftest import sitl_command

FIRST = 150  # ports 14730.., clear of the other tests


def test_a_live_fleet_flies_in_the_scenarios_world_and_records_its_scene(tmp_path) -> None:
    log = tmp_path / "live.mcap"
    done = subprocess.run(
        [*sitl_command(),
         "--scenario", "obstacles", "--duration", "6",
         "--speed", "4", "--first-instance", str(FIRST), "--record", str(log)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "world: 2 actors; one worker flies every vehicle" in done.stdout
    scenes = [m.json() for m in read_messages(log) if m.topic == WORLD_SCENE_TOPIC]
    assert {e["id"] for e in scenes[0]["entities"]} == {"pillar", "sliding box"}
    box_north = [
        e["cubes"][0]["pose"]["position"]["x"] for s in scenes for e in s["entities"] if e["id"] == "sliding box"
    ]
    assert len(box_north) > 40 and box_north[-1] > box_north[0] + 0.5  # 10 m in 60 s of simulation time: it slides
