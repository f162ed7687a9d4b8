"""What an agent observes each period, as a vector, and how its action becomes a command: built from what its formation
law would be given (its measured state, what it hears of the others, the reference), so a policy trained on it flies
as a law unchanged (envs.policy_law).

Field by field (float32, shared frame: NED metres from the scenario's origin, x north, y east):

    0  x_m            own position north (m): the estimate from telemetry (or the truth, EnvSettings.observe_truth)
    1  y_m            own position east (m)
    2  down_m         own height as down (m; negative above the origin)
    3  vx_m_s         own velocity north (m/s)
    4  vy_m_s         own velocity east (m/s)
    5  roll_rad       own attitude, ZYX Euler angles (rad), from ATTITUDE
    6  pitch_rad
    7  yaw_rad        heading from north
    8  p_rad_s        own body rates, FRD (rad/s), from ATTITUDE
    9  q_rad_s
   10  r_rad_s
   11  error_x_m      slot error north, eq. (24): where the slot is less where the vehicle is (m); the slot is the
                      reference plus the agent's slot for a vehicle whose leader is V0, else the leader's heard
                      position less the offset d
   12  error_y_m      slot error east (m)
   13  leader_heard   1 when the slot error is known (the reference, or the leader heard), else 0 (error 0)
   14  mission_time_s mission time (s; 0 at the mission's start)
    then for every other vehicle of the scenario, in id order, six fields:
       heard          1 when the agent hears it now (its leader, its neighbours, those in comm_range_m; with the
                      scenario's link loss and latency), else 0 and the rest 0
       dx_m, dy_m     its heard position less the agent's own (m)
       vx_m_s, vy_m_s its heard velocity (m/s)
       age_s          how old what was heard is (s)
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

from mavfleet.autopilot.params import ParameterStore
from mavfleet.formation.law import Agent, AttitudeCommand, Command, MeasuredState, Neighbour
from mavfleet.formation.reference import Reference

OWN_FIELDS = (
    "x_m",
    "y_m",
    "down_m",
    "vx_m_s",
    "vy_m_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "p_rad_s",
    "q_rad_s",
    "r_rad_s",
    "error_x_m",
    "error_y_m",
    "leader_heard",
    "mission_time_s",
)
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
    out = [own.x_m, own.y_m, own.down_m, own.vx_m_s, own.vy_m_s, own.roll_rad, own.pitch_rad, own.theta_rad,
           *own.rates_frd_rad_s, *(error or (0.0, 0.0)), float(error is not None), t_s]  # fmt: skip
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
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        low[OWN_FIELDS.index(name)], high[OWN_FIELDS.index(name)] = -math.pi, math.pi
    low[OWN_FIELDS.index("mission_time_s")] = 0.0
    return low, high


def others_of(agent: Agent) -> list[int]:
    """The other vehicles of the formation, in id order: the neighbour blocks of the agent's observation."""
    return sorted(v for v in agent.slots if v != agent.id)


class ActionLevel(StrEnum):
    """What an action commands: the formation laws' velocity setpoint (the default), or PX4's OFFBOARD attitude
    or body rates with a collective thrust (SET_ATTITUDE_TARGET)."""

    VELOCITY = "velocity"  # [v_north, v_east] (m/s), flown at the reference's altitude
    ATTITUDE = "attitude"  # [roll, pitch, yaw (rad), thrust 0..1]
    RATES = "rates"  # [p, q, r (body FRD rad/s), thrust 0..1]


ACTION_FIELDS = {
    ActionLevel.VELOCITY: ("v_north_m_s", "v_east_m_s"),
    ActionLevel.ATTITUDE: ("roll_rad", "pitch_rad", "yaw_rad", "thrust"),
    ActionLevel.RATES: ("p_rad_s", "q_rad_s", "r_rad_s", "thrust"),
}


def action_bounds(level: ActionLevel, v_max_m_s: float, params: ParameterStore) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of an action: the velocity within v_max_m_s; the tilt within MPC_TILTMAX_AIR and the rates
    within MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX, the vehicle's parameters; the thrust in [0, 1]."""
    if level == ActionLevel.VELOCITY:
        high = np.array([v_max_m_s, v_max_m_s])
        return -high, high
    if level == ActionLevel.ATTITUDE:
        tilt = math.radians(params["MPC_TILTMAX_AIR"])
        return np.array([-tilt, -tilt, -math.pi, 0.0]), np.array([tilt, tilt, math.pi, 1.0])
    rates = [math.radians(params[n]) for n in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")]
    return np.array([-r for r in rates] + [0.0]), np.array([*rates, 1.0])


def action_command(level: ActionLevel, action, low: np.ndarray, high: np.ndarray) -> Command:
    """An action, clipped to [low, high] (NaN as 0), as a formation law's command."""
    x = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(len(ACTION_FIELDS[level]))), low, high)
    if level == ActionLevel.VELOCITY:
        return Command((float(x[0]), float(x[1])))
    angles = (float(x[0]), float(x[1]), float(x[2]))
    if level == ActionLevel.ATTITUDE:
        return Command((0.0, 0.0), attitude=AttitudeCommand(float(x[3]), euler_rad=angles))
    return Command((0.0, 0.0), attitude=AttitudeCommand(float(x[3]), rates_frd_rad_s=angles))
