"""Learning environments over lockstep fleets, MAVLink in the loop: PettingZoo's ParallelEnv (one agent per vehicle)
and Gymnasium's Env (one vehicle, or the formation as one agent, `gymnasium.make(GYM_ID, scenario=..., vehicle=...)`),
from any scenario (envs.formation_env); a trained policy flies as a formation law (envs.policy_law). Needs the envs
extra: pip install 'mavfleet[envs]'."""

from mavfleet.envs.episode import EnvSettings
from mavfleet.envs.formation_env import GYM_ID, FormationEnv, FormationParallelEnv

__all__ = ["GYM_ID", "EnvSettings", "FormationEnv", "FormationParallelEnv"]
