"""Formation laws as plug-ins: chosen by name per scenario or per vehicle, fed what the vehicle hears, contained
when they misbehave; the shipped consensus and separation-aware laws fly real lockstep flights."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavfleet.formation.consensus import ConsensusSettings
from mavfleet.formation.daemon import command_problem
from mavfleet.formation.law import AttitudeCommand, Command
from mavfleet.logs import McapRecorder
from mavfleet.logs.reader import read_messages
from mavfleet.logs.schemas import events_topic
from mavfleet.tools.scenario import ScenarioError, load_scenario
from tests.strict import run_lockstep

SCENARIOS = Path(__file__).parents[1] / "scenarios"
SHORT, VEE, SWAP2, BOX4 = (SCENARIOS / f"{name}.toml" for name in ("short", "vee", "swap2", "box4"))

USER_LAWS = '''
import math
from mavfleet.tools.examples.slot_law import SlotLaw
from mavfleet.formation.law import Command

HEARD = {}


class Listening(SlotLaw):
    """The example law, noting whom it hears each tick."""

    def step(self, t_s, own, neighbours, reference):
        HEARD.setdefault(self.agent.id, set()).update(neighbours)
        return super().step(t_s, own, neighbours, reference)


class RaisesAt10s(SlotLaw):
    def step(self, t_s, own, neighbours, reference):
        if t_s > 10.0:
            raise RuntimeError("the user's bug")
        return super().step(t_s, own, neighbours, reference)


class NanAt10s(SlotLaw):
    def step(self, t_s, own, neighbours, reference):
        command = super().step(t_s, own, neighbours, reference)
        return Command((math.nan, 0.0)) if t_s > 10.0 else command

'''


@pytest.fixture
def user_laws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    (tmp_path / "user_laws.py").write_text(USER_LAWS)
    monkeypatch.syspath_prepend(str(tmp_path))
    return "user_laws"


def test_a_law_is_chosen_by_name_per_scenario_or_per_vehicle(user_laws: str, tmp_path: Path) -> None:
    s = load_scenario(SHORT, ['formation.law="consensus"', "consensus.gain_1_s=0.3"])
    assert s.formation.law.name == "consensus" and s.formation.law.settings == ConsensusSettings(gain_1_s=0.3)
    assert load_scenario(SHORT).formation.law.name == "holonomic"  # without one: mpc.model, else holonomic
    path = tmp_path / "mixed.toml"
    own = f'id = 2\nlaw = "{user_laws}:Listening"\nlaw_settings = {{ gain_1_s = 2.0 }}\n'
    path.write_text(SHORT.read_text().replace("id = 2\n", own, 1))
    f = load_scenario(path).formation
    assert f.law.name == "holonomic" and f.law_of(1) is f.law
    assert f.law_of(2).cls.__name__ == "Listening" and f.law_of(2).settings.gain_1_s == 2.0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (['formation.law="flocking"'], "formation.law = 'flocking': not a shipped law"),
        (['formation.law="no_such_module:Law"'], "formation.law = 'no_such_module:Law': cannot import no_such_module"),
        (['formation.law="math:sqrt"'], "math has no class sqrt with step()"),
        (['formation.law="consensus"', "consensus.gain=1"], "consensus.gain: unknown key for law 'consensus'"),
        (['formation.law="consensus"', "consensus.gain_1_s=-1"], "consensus.gain_1_s = -1"),
        (['mpc.model="separation"', "mpc.max_neighbours=0"], "mpc.max_neighbours = 0"),
        (['formation.law="separation"', 'mpc.model="unicycle"'], "mpc.model = 'unicycle': formation.law"),
        (["formation.comm_range_m=-1"], "formation.comm_range_m = -1"),
        (["formation.range=3"], "formation.range: unknown key"),
        (["daemon.leader_filter_gain=0.2"], "daemon.leader_filter_gain: moved to mpc.leader_filter_gain"),
    ],
)
def test_a_bad_law_or_setting_is_refused_before_anything_flies(overrides: list[str], message: str) -> None:
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scenario(SHORT, overrides)


def test_bad_vehicle_rows_name_the_vehicle_and_the_key(tmp_path: Path) -> None:
    text = SHORT.read_text()
    cases = {
        'offset_m = [2.0, 2.0]\n': ('offset_m = [2.0, 2.0]\nlaw_settings = { gain_1_s = -1.0 }\nlaw = "consensus"\n',
                                   "vehicle[1].law_settings: consensus.gain_1_s = -1.0"),
        'leader = 1\n': ('leader = 1\nslot_m = [1.0, 1.0]\n', "vehicle[1].slot_m: a slot in the formation's frame"),
        'start_ned_m = [-2.0, -2.0]\n': ('start_ned_m = [-2.0, -2.0]\nneighbours = [7]\n',
                                        "vehicle 2: neighbours: no vehicle 7"),
    }  # fmt: skip
    for old, (new, message) in cases.items():
        path = tmp_path / "bad.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
            load_scenario(path)


def test_an_agent_hears_its_leader_its_neighbours_and_those_in_range(user_laws: str, tmp_path: Path) -> None:
    import user_laws as laws  # noqa: PLC0415 - the module the fixture writes

    named = tmp_path / "vee_neighbours.toml"
    named.write_text(VEE.read_text().replace("id = 4\n", "id = 4\nneighbours = [3]\n"))
    law = f'formation.law="{user_laws}:Listening"'
    run_lockstep(load_scenario(named, [law, "formation.comm_range_m=3.0", 'sim.noise="none"']))
    heard = {vid: sorted(ids) for vid, ids in laws.HEARD.items()}
    # the slots: V1 (0, 0), V2 (-2, -2) and V3 (-2, 2) behind it, V4 (-4, -4) behind V2. Within 3 m: V1-V2,
    # V1-V3 and V2-V4 (2.83 m); V2-V3 are 4 m apart, V3-V4 6.3 m, but V4 names V3 (and only it hears so)
    assert heard == {1: [2, 3], 2: [1, 4], 3: [1], 4: [2, 3]}, heard


@pytest.mark.parametrize(
    ("law", "broken", "why"),
    [
        ("RaisesAt10s", 2, "raised RuntimeError: the user's bug"),  # a follower: the leader flies on
        ("NanAt10s", 1, "returned a NaN or an infinity"),  # the root: its follower holds with it
    ],
)
def test_a_law_that_misbehaves_holds_its_vehicle_and_the_flight_goes_on(
    user_laws: str, tmp_path: Path, law: str, broken: int, why: str
) -> None:
    path = tmp_path / "short.toml"
    text = SHORT.read_text().replace(f"id = {broken}\n", f'id = {broken}\nlaw = "{user_laws}:{law}"\n', 1)
    path.write_text(text)
    recorder = McapRecorder(tmp_path / "run.mcap", {"test": "misbehaving law"})
    try:
        result = run_lockstep(load_scenario(path), recorder=recorder)
    finally:
        recorder.close()
    line = f"vehicle {broken}: law {user_laws}:{law} {why}: holding position"
    assert line in result.log, result.log
    assert any(line.startswith(f"vehicle {broken}: landed and disarmed") for line in result.log)
    other = 3 - broken
    assert any(line.startswith(f"vehicle {other}: landed and disarmed") for line in result.log)
    events = [m.decode()["message"] for m in read_messages(tmp_path / "run.mcap") if m.topic == events_topic(broken)]
    assert any(e.startswith(f"Formation law {user_laws}:{law} {why}") for e in events), events
    if broken == 2:  # the rest of the formation flies its mission
        v1 = next(f for f in result.followers if f.vehicle == 1)
        assert v1.whole.rms_x_m < 0.05 and v1.whole.rms_y_m < 0.05


def test_the_consensus_law_keeps_every_vehicle_in_its_slot() -> None:
    result = run_lockstep(load_scenario(BOX4, ['formation.law="consensus"']))
    for row in result.slots:  # 0.04-0.05 m RMS, 0.18 m at worst in the transit's starts and stops
        w = row.whole
        assert w.rms_x_m < 0.1 and w.rms_y_m < 0.1 and w.max_x_m < 0.4 and w.max_y_m < 0.4, (row.vehicle, w)
    assert result.separation.distance_m > 2.5


@pytest.mark.slow
def test_the_separation_law_keeps_its_distance_where_plain_nd_mpc_flies_through() -> None:
    kept = run_lockstep(load_scenario(SWAP2))
    plain = run_lockstep(load_scenario(SWAP2, ['formation.law="holonomic"']))
    assert kept.separation.distance_m > 1.0 and kept.separation.pairs_below == 0, kept.separation
    assert plain.separation.distance_m < 0.5 and plain.separation.pairs_below == 1, plain.separation
    for row in kept.slots:  # and both are in their slots once past each other
        after = (row.t_s > 12.0) & (row.t_s < 20.0)
        assert np.abs(row.error_ne_m[after]).max() < 0.3, (row.vehicle, np.abs(row.error_ne_m[after]).max())


def test_every_kind_of_bad_return_is_named() -> None:
    cases = [
        ((0.0, 0.0), "returned tuple, not a Command"),
        (Command(("a", 0.0)), "returned a velocity that is not two numbers"),
        (Command((0.0, 0.0, 0.0)), "returned a velocity of 3 numbers, not 2"),
        (Command((0.0, math.inf)), "returned a NaN or an infinity"),
        (Command((0.0, 0.0), down_m=math.nan), "returned a NaN or an infinity"),
        (Command((0.0, 0.0), plan=np.zeros((3, 3))), "returned a plan of shape (3, 3)"),
        (Command((0.0, 0.0), plan=np.full((2, 2), np.nan)), "returned a plan of shape (2, 2), not rows x 2 finite"),
        (Command((0.0, 0.0), attitude=(0.0, 0.0, 0.0)), "returned an attitude of tuple, not an AttitudeCommand"),
        (Command((0.0, 0.0), attitude=AttitudeCommand(1.5)), "returned a thrust of 1.5, outside [0, 1]"),
        (Command((0.0, 0.0), attitude=AttitudeCommand(0.5, euler_rad=(0.0, 0.0))), "returned an attitude or rates"),
        (
            Command((0.0, 0.0), attitude=AttitudeCommand(0.5, rates_frd_rad_s=(0.0, math.nan, 0.0))),
            "returned an attitude or rates with a NaN",
        ),
    ]
    for command, why in cases:
        assert command_problem(command).startswith(why), (command, command_problem(command))
    assert command_problem(Command((1.0, -1.0), plan=np.zeros((20, 2)))) is None
    assert command_problem(Command((0.0, 0.0), attitude=AttitudeCommand(0.5, euler_rad=(0.1, 0.0, 1.0)))) is None
