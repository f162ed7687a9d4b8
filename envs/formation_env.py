"""The environments: a PettingZoo ParallelEnv with one agent per vehicle of a scenario, and a Gymnasium Env for one
vehicle (the others fly their scenario's law) or for the whole formation as one agent.

    from mavfleet.envs import FormationParallelEnv, FormationEnv
    env = FormationParallelEnv("paper")                  # a shipped scenario's name, or a scenario file
    obs, infos = env.reset(seed=1)                       # `mavfleet run paper --set sim.seed=1`'s fleet
    obs, rewards, terminations, truncations, infos = env.step({a: env.action_space(a).sample() for a in env.agents})

An agent's action, at EnvSettings.action_level (envs.observation.ActionLevel): by default the formation laws' own,
[v_north m/s, v_east m/s] within the scenario law's v_max_m_s, sent as a SET_POSITION_TARGET_LOCAL_NED over MAVLink
to our autopilot, which flies it at the reference's altitude (the daemon's setpoint, as for every formation law); or
[roll, pitch, yaw rad, thrust 0..1] or [p, q, r rad/s, thrust 0..1] as PX4's OFFBOARD SET_ATTITUDE_TARGET, within
the vehicle's MPC_TILTMAX_AIR and MC_*RATE_MAX. Its observation: envs.observation (field by field). Its reward each
period: -(rho_x e_x^2 + rho_y e_y^2 + mu |v|^2), the paper's J (eq. 21) on the true slot error (eq. 24) and the
commanded velocity (the true one at the attitude and rates levels), and -end_penalty when a separation or a crash
ends the episode (terminated); the mission's end truncates it. `reward_fn(vehicle, info) -> float` replaces the
default.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:
    raise ImportError(f"mavfleet.envs needs gymnasium and pettingzoo ({exc.name} is missing): "
                      "pip install 'mavfleet[envs]'") from None  # fmt: skip

from mavfleet.autopilot.params import ParameterStore
from mavfleet.formation.law import Command
from mavfleet.sitl.airframe import autopilot_defaults
from mavfleet.tools.scenario import Scenario, load_scenario

from .episode import EnvSettings, Episode, Outcome, default_weights
from .observation import (
    ACTION_FIELDS,
    ActionLevel,
    action_bounds,
    action_command,
    observation_bounds,
    observe,
    others_of,
)
from .render import render_tracks

DEFAULT_V_MAX_M_S = 3.0  # the velocity bound when the scenario's law has no v_max_m_s


class _Formation:
    """What both environments share: the scenario, the episode, observations, actions and rewards per vehicle."""

    metadata = {"render_modes": ["rgb_array"], "name": "mavfleet_formation_v0", "render_fps": 10}

    def __init__(self, scenario: str | Scenario, vehicles: list[int] | None = None,
                 settings: EnvSettings | None = None, reward_fn: Callable[[int, dict], float] | None = None,
                 overrides: list[str] | None = None, render_mode: str | None = "rgb_array") -> None:  # fmt: skip
        # a file or a shipped scenario's name, as `mavfleet run` takes it, or a Scenario already read
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides or [])
        ids = [v.id for v in self.scenario.formation.vehicles]
        self.vehicle_ids = list(vehicles or ids)
        unknown = [a for a in self.vehicle_ids if a not in ids]
        if unknown:
            raise ValueError(f"vehicles {unknown}: not vehicles of {self.scenario.source} (ids {ids})")
        self.settings = settings or EnvSettings()
        self.weights = self.settings.weights or default_weights(self.scenario)
        self.reward_fn = reward_fn
        self.render_mode = render_mode
        self.v_max_m_s = float(getattr(self.scenario.formation.law.settings, "v_max_m_s", DEFAULT_V_MAX_M_S))
        self.episode: Episode | None = None
        self._ids = ids
        level = self.settings.action_level
        setup = self.scenario.simulation.setup(self.vehicle_ids[0])  # the bounds are the first vehicle's parameters
        params = ParameterStore(dict(setup.params), autopilot_defaults(setup.airframe))
        low, high = action_bounds(level, self.v_max_m_s, params)
        self._low, self._high = low.astype(np.float32), high.astype(np.float32)
        self.action_size = len(ACTION_FIELDS[level])

    def vehicle_observation_space(self) -> spaces.Box:
        low, high = observation_bounds(len(self._ids))
        return spaces.Box(low, high, dtype=np.float32)

    def vehicle_action_space(self) -> spaces.Box:
        return spaces.Box(self._low, self._high, dtype=np.float32)

    def _start(self, seed: int | None) -> None:
        """A new episode; with `seed`, the fleet `mavfleet run SCENARIO --set sim.seed=SEED` flies."""
        if self.episode is not None:
            self.episode.close()
        scenario = self.scenario
        if seed is not None:
            sim = scenario.simulation
            scenario = replace(scenario, simulation=replace(sim, sim=replace(sim.sim, seed=int(seed))))
        self.episode = Episode(scenario, self.vehicle_ids, self.settings)
        self.episode.start()

    def _command(self, vehicle: int, action) -> Command:
        """The action, clipped to the space, as the law's command."""
        return action_command(self.settings.action_level, action, self._low, self._high)

    def _observation(self, vehicle: int) -> np.ndarray:
        ep = self.episode
        law = ep.laws[vehicle]
        i = law.inputs
        own = ep.true_own(vehicle) if self.settings.observe_truth else i.own
        return observe(law.agent, others_of(law.agent), i.t_s, own, i.neighbours, i.reference)

    def _info(self, vehicle: int, outcome: Outcome | None) -> dict:
        law = self.episode.laws[vehicle]
        info = {"vehicle": vehicle, "mission_time_s": law.inputs.t_s}
        if outcome is not None:
            info["true_error_m"] = outcome.true_errors[vehicle]
            if self.settings.action_level == ActionLevel.VELOCITY:
                info["effort_m_s"] = law.command.velocity_ne_m_s  # the commanded velocity, eq. (21)'s u
            else:  # what the attitude or rates made of it: the true horizontal velocity
                info["effort_m_s"] = tuple(self.episode.fleet.truth(vehicle).velocity_ned_m_s[:2])
            if outcome.crashed:
                info["ended"] = outcome.crashed
        return info

    def _reward(self, vehicle: int, info: dict, outcome: Outcome) -> float:
        if self.reward_fn is not None:
            return float(self.reward_fn(vehicle, info))
        rx, ry, mu = self.weights
        ex, ey = outcome.true_errors[vehicle]
        vn, ve = info["effort_m_s"]
        reward = -(rx * ex * ex + ry * ey * ey + mu * (vn * vn + ve * ve))
        return reward - (self.settings.end_penalty if outcome.crashed else 0.0)

    def _advance(self, actions: dict[int, object]) -> Outcome:
        return self.episode.advance({v: self._command(v, a) for v, a in actions.items()})

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array" or self.episode is None:
            return None
        return render_tracks(self.episode)

    def close(self) -> None:
        if self.episode is not None:
            self.episode.close()
            self.episode = None


class FormationParallelEnv(_Formation, ParallelEnv):
    """PettingZoo's ParallelEnv: agent "vehicle_K" flies vehicle K of the scenario (by default every vehicle)."""

    def __init__(self, scenario: str | Scenario = "paper", **kw) -> None:
        super().__init__(scenario, **kw)
        self.possible_agents = [f"vehicle_{v}" for v in self.vehicle_ids]
        self.agents: list[str] = []
        self._vehicle = dict(zip(self.possible_agents, self.vehicle_ids, strict=True))
        self._observation_space, self._action_space = self.vehicle_observation_space(), self.vehicle_action_space()

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_space  # one object for the env's life, as PettingZoo asks

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        self._start(seed)
        self.agents = list(self.possible_agents)
        obs = {n: self._observation(v) for n, v in self._vehicle.items()}
        return obs, {n: self._info(v, None) for n, v in self._vehicle.items()}

    def step(self, actions: dict[str, object]):
        outcome = self._advance({self._vehicle[n]: a for n, a in actions.items() if n in self.agents})
        names = list(self.agents)
        obs = {n: self._observation(self._vehicle[n]) for n in names}
        infos = {n: self._info(self._vehicle[n], outcome) for n in names}
        rewards = {n: self._reward(self._vehicle[n], infos[n], outcome) for n in names}
        terminated = outcome.crashed is not None
        truncated = outcome.mission_over and not terminated
        if terminated or truncated:
            self.agents = []
        return obs, rewards, dict.fromkeys(names, terminated), dict.fromkeys(names, truncated), infos

    def state(self) -> np.ndarray:
        return np.concatenate([self._observation(v) for v in self.vehicle_ids])


class FormationEnv(_Formation, gymnasium.Env):
    """Gymnasium's Env: `vehicle=K` flies vehicle K while the others fly their scenario's law; `vehicle=None` flies
    the whole formation as one agent (the vehicles' observations and actions concatenated in id order, the reward
    their sum)."""

    def __init__(self, scenario: str | Scenario = "paper", vehicle: int | None = None, **kw) -> None:
        super().__init__(scenario, vehicles=[vehicle] if vehicle is not None else None, **kw)
        n = len(self.vehicle_ids)
        one_obs, one_act = self.vehicle_observation_space(), self.vehicle_action_space()
        self.observation_space = spaces.Box(np.tile(one_obs.low, n), np.tile(one_obs.high, n), dtype=np.float32)
        self.action_space = spaces.Box(np.tile(one_act.low, n), np.tile(one_act.high, n), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # gymnasium.Env's: seeds self.np_random
        self._start(seed)
        return self._obs(), {"vehicles": {v: self._info(v, None) for v in self.vehicle_ids}}

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._observation(v) for v in self.vehicle_ids])

    def step(self, action):
        parts = np.asarray(action, dtype=float).reshape(len(self.vehicle_ids), self.action_size)
        outcome = self._advance(dict(zip(self.vehicle_ids, parts, strict=True)))
        infos = {v: self._info(v, outcome) for v in self.vehicle_ids}
        reward = sum(self._reward(v, infos[v], outcome) for v in self.vehicle_ids)
        terminated = outcome.crashed is not None
        truncated = outcome.mission_over and not terminated
        return self._obs(), float(reward), terminated, truncated, {"vehicles": infos}


GYM_ID = "mavfleet/Formation-v0"  # gymnasium.make(GYM_ID, scenario="paper", vehicle=2)
if GYM_ID not in gymnasium.registry:
    gymnasium.register(id=GYM_ID, entry_point="mavfleet.envs.formation_env:FormationEnv")
