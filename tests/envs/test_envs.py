"""mavfleet.envs: PettingZoo's and Gymnasium's checkers on real lockstep fleets (JSBSim, our autopilot, MAVLink to
the daemon), the same seed the same episode, rewards from what the vehicles did, the ends, and a policy flown as a
formation law."""

from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

from mavfleet.envs import GYM_ID, EnvSettings, FormationEnv, FormationParallelEnv
from mavfleet.envs.observation import NEIGHBOUR_FIELDS, OWN_FIELDS, observation_size
from mavfleet.envs.policies import slot_pull
from mavfleet.formation.laws import LawError
from mavfleet.tools.cli import main

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"


def rollout(env: FormationParallelEnv, policy, seed: int, steps: int | None = None):
    """(observations, rewards, infos) of every step of one episode, up to `steps`."""
    obs, _ = env.reset(seed=seed)
    seen, rewards, infos = [obs], [], []
    while env.agents and (steps is None or len(rewards) < steps):
        obs, r, _, _, info = env.step({a: policy(a, obs[a]) for a in env.agents})
        seen.append(obs)
        rewards.append(r)
        infos.append(info)
    return seen, rewards, infos


def test_pettingzoos_parallel_api_test_passes() -> None:
    env = FormationParallelEnv(str(TINY))
    parallel_api_test(env, num_cycles=40)
    env.close()


@pytest.mark.parametrize("vehicle", [2, None])
def test_gymnasiums_env_checker_passes_for_one_vehicle_and_for_the_formation(vehicle) -> None:
    env = gymnasium.make(GYM_ID, scenario=str(TINY), vehicle=vehicle)
    check_env(env.unwrapped)
    env.close()


def test_the_same_seed_gives_the_same_episode_and_another_seed_another() -> None:
    env = FormationParallelEnv(str(TINY))
    policy = lambda a, o: slot_pull(o)  # noqa: E731
    a_obs, a_rewards, _ = rollout(env, policy, seed=3, steps=40)
    b_obs, b_rewards, _ = rollout(env, policy, seed=3, steps=40)
    c_obs, _, _ = rollout(env, policy, seed=4, steps=40)
    env.close()
    for x, y in zip(a_obs, b_obs, strict=True):
        for agent in x:
            assert np.array_equal(x[agent], y[agent])  # bit for bit
    assert a_rewards == b_rewards
    assert not np.array_equal(a_obs[-1]["vehicle_2"], c_obs[-1]["vehicle_2"])  # the noise is the seed's


def test_an_agent_observes_its_estimate_its_slot_error_and_what_it_hears() -> None:
    env = FormationParallelEnv(str(TINY))
    obs, _ = env.reset(seed=1)
    o = obs["vehicle_2"]
    assert o.shape == (observation_size(2),) == (len(OWN_FIELDS) + len(NEIGHBOUR_FIELDS),)
    field = dict(zip(OWN_FIELDS, o[: len(OWN_FIELDS)], strict=True))
    truth = env.episode.truth_ned(2)
    # its own state is the estimate (tiny starts vehicle 2 at -2, -2): near the truth, not equal to it
    assert field["x_m"] == pytest.approx(truth[0], abs=0.3) and field["x_m"] != np.float32(truth[0])
    assert field["leader_heard"] == 1.0 and field["mission_time_s"] == 0.0
    heard, dx, dy = o[len(OWN_FIELDS) : len(OWN_FIELDS) + 3]
    assert heard == 1.0 and dx == pytest.approx(2.0, abs=0.3) and dy == pytest.approx(2.0, abs=0.3)  # vehicle 1
    # the truth by option
    env.close()
    truth_env = FormationParallelEnv(str(TINY), settings=EnvSettings(observe_truth=True))
    obs, _ = truth_env.reset(seed=1)
    assert obs["vehicle_2"][0] == pytest.approx(truth_env.episode.truth_ned(2)[0], abs=1e-5)
    truth_env.close()


def test_a_scripted_policy_flies_the_formation_and_its_reward_is_the_true_error() -> None:
    env = FormationParallelEnv(str(TINY))
    _, rewards, infos = rollout(env, lambda a, o: slot_pull(o), seed=1)
    env.close()
    assert len(rewards) == 150  # the 15 s mission at 10 Hz, truncated at its end
    errors = np.array([info["vehicle_2"]["true_error_m"] for info in infos])
    assert np.sqrt(np.mean(errors**2, axis=0)).max() < 1.0  # it really flew to its slot, from ground truth
    rx, ry, mu = env.weights
    ex, ey = infos[50]["vehicle_2"]["true_error_m"]
    vn, ve = infos[50]["vehicle_2"]["effort_m_s"]
    assert rewards[50]["vehicle_2"] == pytest.approx(-(rx * ex**2 + ry * ey**2 + mu * (vn**2 + ve**2)))


def test_flying_into_each_other_ends_the_episode_with_the_penalty() -> None:
    env = FormationParallelEnv(str(TINY))

    def collide(agent, obs):  # vehicle 2 flies at vehicle 1 (its relative position), vehicle 1 holds
        return np.array(obs[len(OWN_FIELDS) + 1 : len(OWN_FIELDS) + 3]) * 2.0 if agent == "vehicle_2" else np.zeros(2)

    _, rewards, infos = rollout(env, collide, seed=1)
    env.close()
    assert len(rewards) < 150
    assert "apart" in infos[-1]["vehicle_2"]["ended"]
    assert rewards[-1]["vehicle_1"] < -env.settings.end_penalty + 1e-9


def test_a_users_reward_replaces_the_default_and_render_draws_the_tracks() -> None:
    env = FormationParallelEnv(str(TINY), reward_fn=lambda vehicle, info: -math.hypot(*info["true_error_m"]))
    _, rewards, infos = rollout(env, lambda a, o: slot_pull(o), seed=1, steps=20)
    assert rewards[-1]["vehicle_1"] == pytest.approx(-math.hypot(*infos[-1]["vehicle_1"]["true_error_m"]))
    image = env.render()
    env.close()
    assert image.shape == (400, 400, 3) and image.dtype == np.uint8
    assert (image != 255).any(axis=2).sum() > 20  # the tracks drawn


def test_bad_input_is_refused_naming_it() -> None:
    with pytest.raises(ValueError, match=r"vehicles \[7\]: not vehicles of .*tiny.toml \(ids \[1, 2\]\)"):
        FormationParallelEnv(str(TINY), vehicles=[7])
    env = FormationParallelEnv(str(TINY))
    obs, _ = env.reset(seed=1)
    _, rewards, _, _, _ = env.step({a: np.array([np.nan, 1e9]) for a in env.agents})  # NaN as 0, clipped
    assert all(math.isfinite(r) for r in rewards.values())
    assert env.episode.laws[1].command.velocity_ne_m_s == (0.0, env.v_max_m_s)
    env.close()
    with pytest.raises(LawError, match="policy.policy: name the trained policy"):
        FormationEnv(str(TINY), overrides=['formation.law="mavfleet.envs.policy_law:PolicyLaw"'], vehicle=1).reset()


def test_a_policy_flies_as_a_formation_law_through_the_daemon() -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["run", str(TINY), "--quiet", "--set", 'formation.law="mavfleet.envs.policy_law:PolicyLaw"',
                     "--set", 'policy.policy="mavfleet.envs.policies:slot_pull"'])  # fmt: skip
    assert code == 0
    rows = {line.split()[0]: line.split() for line in out.getvalue().splitlines() if line.strip().startswith("V")}
    assert float(rows["V2"][2]) < 1.0  # RMS x against its slot (m): flown as in the environment


def test_a_crash_into_the_worlds_pillar_ends_the_episode() -> None:
    env = FormationParallelEnv("obstacles")  # a pillar stands at 10 m north, 4 m west

    def at_the_pillar(agent, obs):
        if agent != "vehicle_2":
            return np.zeros(2)
        to = np.array([10.0 - obs[0], -4.0 - obs[1]])
        return 3.0 * to / max(np.linalg.norm(to), 1e-6)

    _, rewards, infos = rollout(env, at_the_pillar, seed=1, steps=200)
    env.close()
    assert len(rewards) < 200
    assert infos[-1]["vehicle_2"]["ended"].startswith("vehicle 2 crashed into pillar at ")
    assert rewards[-1]["vehicle_2"] < -env.settings.end_penalty


def test_attitude_and_rates_actions_fly_through_offboard_attitude_setpoints() -> None:
    from mavfleet.envs.observation import ActionLevel

    yaw = OWN_FIELDS.index("yaw_rad")
    env = FormationEnv(str(TINY), vehicle=1, settings=EnvSettings(action_level=ActionLevel.ATTITUDE))
    assert env.action_space.shape == (4,) and env.action_space.high[3] == 1.0
    obs, _ = env.reset(seed=1)
    for _ in range(15):  # full of thrust, level: up
        obs, *_ = env.step(np.array([0.0, 0.0, obs[yaw], 0.75], np.float32))
    high = -env.episode.truth_ned(1)[2]
    for _ in range(10):  # nose down 0.2 rad, heading held: north
        obs, *_ = env.step(np.array([0.0, -0.2, obs[yaw], 0.6], np.float32))
    truth = env.episode.fleet.truth(1)
    assert high > 3.0 and truth.velocity_ned_m_s[0] > 1.0, (high, truth.velocity_ned_m_s)
    assert truth.euler_rad[1] == pytest.approx(-0.2, abs=0.05)  # the autopilot holds the commanded pitch
    env.close()
    env = FormationEnv(str(TINY), vehicle=1, settings=EnvSettings(action_level=ActionLevel.RATES))
    obs, _ = env.reset(seed=1)
    start = obs[yaw]
    for _ in range(20):  # up, turning right at 0.5 rad/s
        obs, *_ = env.step(np.array([0.0, 0.0, 0.5, 0.7], np.float32))
    turned = (obs[yaw] - start) % (2 * math.pi)
    assert turned == pytest.approx(0.5 * 2.0, abs=0.25)  # 2 s at 0.5 rad/s, as the estimate saw it
    env.close()
