"""Roll out policies in the formation environment: a random one and slot_pull, an episode each, with their returns.

    pip install 'mavfleet[envs]'
    python -m mavfleet.envs.rollout [--scenario paper] [--seed 1]

It trains nothing (no trainer is a dependency of mavfleet). To train, hand the environment to any library that
takes PettingZoo's ParallelEnv or Gymnasium's Env, e.g. Stable-Baselines3 on one vehicle:

    import gymnasium, mavfleet.envs
    from stable_baselines3 import PPO
    env = gymnasium.make("mavfleet/Formation-v0", scenario="paper", vehicle=2)
    PPO("MlpPolicy", env).learn(200_000)

then fly what it learnt as a formation law (envs.policy_law) with `policy.policy` naming a function that calls it.
"""

from __future__ import annotations

import argparse

import numpy as np

from mavfleet.envs import FormationParallelEnv
from mavfleet.envs.policies import slot_pull


def rollout(env: FormationParallelEnv, policy, seed: int) -> tuple[dict[str, float], int, str]:
    """One episode: each agent's return, the steps, and how it ended."""
    obs, _ = env.reset(seed=seed)
    returns = dict.fromkeys(env.agents, 0.0)
    steps, ended = 0, "the mission's end"
    while env.agents:
        obs, rewards, terminations, _, infos = env.step({a: policy(a, obs[a]) for a in env.agents})
        steps += 1
        for a, r in rewards.items():
            returns[a] += r
        for a, done in terminations.items():
            if done:
                ended = infos[a].get("ended", "terminated")
    return returns, steps, ended


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    env = FormationParallelEnv(args.scenario)
    rng = np.random.default_rng(args.seed)
    policies = {"random": lambda a, o: env.action_space(a).low + rng.random(2) * (env.action_space(a).high -
                                                                                 env.action_space(a).low),
                "slot_pull": lambda a, o: slot_pull(o)}  # fmt: skip
    for name, policy in policies.items():
        returns, steps, ended = rollout(env, policy, args.seed)
        text = ", ".join(f"{a} {r:.1f}" for a, r in returns.items())
        print(f"{name}: {steps} steps, ended by {ended}; returns {text}")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
