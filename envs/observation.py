"""What an agent observes each period, as a vector, and how its action becomes a command: built from what its formation
law would be given (its measured state, what it hears of the others, the reference), so a policy trained on it flies
as a law unchanged (envs.policy_law).

Field by field (float32, shared frame: NED metres from the scenario's origin, x north, y east):

    0  x_m            own position north (m): the estimate from telemetry (or the truth, EnvSettings.observe_truth)
    1  y_m            own position east (m)
    2  down_m         own height as down (m; negative above the origin)
    3  vx_m_s         own velocity north (m/s)
    4  vy_m_s         own velocity east (m/s)
    5  error_x_m      slot error north, eq. (24): where the slot is less where the vehicle is (m); the slot is the
                      reference plus the agent's slot for a vehicle whose leader is V0, else the leader's heard
                      position less the offset d
    6  error_y_m      slot error east (m)
    7  leader_heard   1 when the slot error is known (the reference, or the leader heard), else 0 (error 0)
    8  mission_time_s mission time (s; 0 at the mission's start)
    then for every other vehicle of the scenario, in id order, six fields:
       heard          1 when the agent hears it now (its leader, its neighbours, those in comm_range_m; with the
                      scenario's link loss and latency), else 0 and the rest 0
       dx_m, dy_m     its heard position less the agent's own (m)
       vx_m_s, vy_m_s its heard velocity (m/s)
       age_s          how old what was heard is (s)
"""

from __future__ import annotations

import numpy as np

from mavfleet.formation.law import Agent, Command, MeasuredState, Neighbour
from mavfleet.formation.reference import Reference

OWN_FIELDS = ("x_m", "y_m", "down_m", "vx_m_s", "vy_m_s", "error_x_m", "error_y_m", "leader_heard", "mission_time_s")
NEIGHBOUR_FIELDS = ("heard", "dx_m", "dy_m", "vx_m_s", "vy_m_s", "age_s")


def observation_size(vehicles: int) -> int:
    return len(OWN_FIELDS) + len(NEIGHBOUR_FIELDS) * (vehicles - 1)


def slot_error(agent: Agent, t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour],
               reference: Reference | None) -> tuple[float, float] | None:  # fmt: skip
    """Eq. (24) as the agent can know it: the slot less its position (N, E m), None when its leader is not heard."""
    if reference is not None:
        (n, e, _), _ = reference.sample(t_s)
        return (n + agent.slot_m[0] - own.x_m, e + agent.slot_m[1] - own.y_m)
    lead = neighbours.get(agent.leader)
    if lead is None:
        return None
    return (lead.state.x_m - agent.offset_m[0] - own.x_m, lead.state.y_m - agent.offset_m[1] - own.y_m)


def observe(agent: Agent, others: list[int], t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour],
            reference: Reference | None) -> np.ndarray:  # fmt: skip
    """The agent's observation vector (the module docstring gives each field)."""
    error = slot_error(agent, t_s, own, neighbours, reference)
    out = [own.x_m, own.y_m, own.down_m, own.vx_m_s, own.vy_m_s, *(error or (0.0, 0.0)), float(error is not None),
           t_s]  # fmt: skip
    for vid in others:
        n = neighbours.get(vid)
        if n is None:
            out += [0.0] * len(NEIGHBOUR_FIELDS)
        else:
            out += [1.0, n.state.x_m - own.x_m, n.state.y_m - own.y_m, n.state.vx_m_s, n.state.vy_m_s, n.age_s]
    return np.nan_to_num(np.asarray(out, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)


def observation_bounds(vehicles: int) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation space: unbounded positions and velocities, the flags in [0, 1], time >= 0."""
    size = observation_size(vehicles)
    low, high = np.full(size, -np.inf, dtype=np.float32), np.full(size, np.inf, dtype=np.float32)
    flags = [OWN_FIELDS.index("leader_heard")]
    flags += [len(OWN_FIELDS) + len(NEIGHBOUR_FIELDS) * k for k in range(vehicles - 1)]
    low[flags], high[flags] = 0.0, 1.0
    low[OWN_FIELDS.index("mission_time_s")] = 0.0
    return low, high


def others_of(agent: Agent) -> list[int]:
    """The other vehicles of the formation, in id order: the neighbour blocks of the agent's observation."""
    return sorted(v for v in agent.slots if v != agent.id)


ACTION_SIZE = 2  # v_north, v_east (m/s)


def velocity_command(action, low: np.ndarray, high: np.ndarray) -> Command:
    """An action [v_north, v_east] (m/s), clipped to [low, high] (NaN as 0), as a formation law's command."""
    x = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(ACTION_SIZE)), low, high)
    return Command((float(x[0]), float(x[1])))
