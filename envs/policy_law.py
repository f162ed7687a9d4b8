"""A trained policy as a formation law: what learnt in mavfleet.envs flies through the daemon unchanged, in lockstep,
live against a SITL fleet, and against PX4 or ArduPilot vehicles.

    mavfleet run paper --set 'formation.law="mavfleet.envs.policy_law:PolicyLaw"' --set 'policy.policy="mine:act"'

Each period the law builds the observation the environment gave the policy in training (envs.observation, from the
same inputs: the measured state, what it hears, the reference) and flies the policy's action as the environment did
(envs.observation.action_command), at the level it was trained at. `policy.policy` names a callable `obs -> action`
(numpy in, array-like out), or a class or factory taking no argument that returns one, built once per vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass

from mavfleet.autopilot.params import ParameterStore
from mavfleet.formation.law import Command, Law
from mavfleet.formation.laws import LawError, import_named

from .observation import ActionLevel, action_bounds, action_command, observe, others_of


@dataclass(frozen=True)
class PolicySettings:
    """policy: `module:name` of the policy (see the module's docstring). v_max_m_s: the action's bound (m/s), the
    environment's (its scenario law's v_max_m_s) in training. factory: `policy` names a factory to call once.
    action_level: "velocity", "attitude" or "rates", as the environment's EnvSettings.action_level in training (the
    attitude and rates within the autopilot's default MPC_TILTMAX_AIR and MC_*RATE_MAX)."""

    policy: str = ""
    v_max_m_s: float = 3.0
    factory: bool = False
    action_level: str = ActionLevel.VELOCITY.value


class PolicyLaw(Law):
    Settings = PolicySettings
    table = "policy"
    needs_heading = True  # the observation holds the attitude and rates (ATTITUDE)

    def __init__(self, agent, settings: PolicySettings) -> None:
        super().__init__(agent, settings)
        if not settings.policy:
            raise LawError("policy.policy: name the trained policy as module:name")
        policy = import_named(settings.policy, "policy.policy")
        policy = policy() if settings.factory else policy
        if not callable(policy):
            raise LawError(f"policy.policy = {settings.policy!r}: not a callable obs -> action")
        self._policy = policy
        try:
            self._level = ActionLevel(settings.action_level)
        except ValueError:
            raise LawError(f"policy.action_level = {settings.action_level!r}: one of "
                           f"{', '.join(x.value for x in ActionLevel)}") from None  # fmt: skip
        self._low, self._high = action_bounds(self._level, settings.v_max_m_s, ParameterStore())
        self._others = others_of(agent)

    def step(self, t_s, own, neighbours, reference) -> Command:
        obs = observe(self.agent, self._others, t_s, own, neighbours, reference)
        return action_command(self._level, self._policy(obs), self._low, self._high)
