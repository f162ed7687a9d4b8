"""Policies for mavfleet.envs, to roll out, compare a trained one with, or fly as a formation law (envs.policy_law).

    mavfleet run paper --set 'formation.law="mavfleet.envs.policy_law:PolicyLaw"' \\
        --set 'policy.policy="mavfleet.envs.policies:slot_pull"'

A policy is a callable from an agent's observation (envs.observation, numpy float32) to its action [v_north,
v_east] (m/s); the environment and the law clip it to the scenario's bound.
"""

from __future__ import annotations

import numpy as np

from mavfleet.envs.observation import OWN_FIELDS

GAIN_1_S = 1.0  # slot_pull's pull toward the slot (1/s)
_EX, _EY = OWN_FIELDS.index("error_x_m"), OWN_FIELDS.index("error_y_m")


def slot_pull(obs: np.ndarray) -> np.ndarray:
    """Fly toward the slot at GAIN_1_S times its error (a proportional law: no feed-forward, no neighbours)."""
    return GAIN_1_S * np.array([obs[_EX], obs[_EY]])


def hover(obs: np.ndarray) -> np.ndarray:
    """Stand still."""
    return np.zeros(2)
