"""The formation-law contract: what an agent's law is given each period and what it returns.

A formation law is a class, named `module:Class` in a scenario (`[formation] law = "mypkg.laws:Flock"`,
or per vehicle) or by a shipped name (mavfleet.formation.laws). The daemon builds one instance per
vehicle it flies, `Law(agent, settings)`: `agent` says who the vehicle is in the formation (Agent) and
`settings` is the law's `Settings` dataclass, built from the law's table in the scenario (its fields
are the table's keys, each documented with its unit; an unknown key is refused before anything flies).

Once per agent period (`period_s`) the daemon calls

    command = law.step(t_s, own, neighbours, reference)

- t_s: mission time (s; 0 = the mission starts);
- own: the vehicle's measured state (MeasuredState, shared frame);
- neighbours: {vehicle id: Neighbour} for every vehicle this agent hears (its leader, its
  `neighbours`, those within `comm_range_m`), each with its state and plan as it published them and
  the age of that information;
- reference: the formation's reference (V0, mavfleet.formation.reference.Reference) when the agent
  has it (its leader is V0), else None;

and returns a Command: the horizontal velocity (NED m/s), optionally a heading, an altitude and a plan
to publish to its neighbours. A law that raises, returns a non-finite or wrong-shaped command or (live)
runs over its period makes its vehicle hold; the rest of the formation flies on (formation.daemon).

Frames: the shared frame is NED metres from the scenario's origin (x north, y east, down), headings
in radians from north. `hold()` is called when the agent stops flying the law (its leader is lost):
the next step starts from rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from mavfleet.formation.reference import Reference

Configuration = tuple[float, float, float]  # x north (m), y east (m), theta heading (rad), shared frame


@dataclass(frozen=True)
class MeasuredState:
    """A vehicle as its telemetry says: shared-frame position (m), heading (rad), velocity (NED m/s),
    height as down (m) and the vehicle's clock (us) at the measurement; for a law that `needs_heading` also its
    roll and pitch (rad) and body rates (FRD rad/s) from ATTITUDE (0 otherwise, and in what neighbours publish)."""

    x_m: float
    y_m: float
    theta_rad: float
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    down_m: float = 0.0
    time_us: int = 0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    rates_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def configuration(self) -> Configuration:
        return (self.x_m, self.y_m, self.theta_rad)


@dataclass(frozen=True)
class Neighbour:
    """What an agent hears of another: its state and plan as it published them, `age_s` old (s, on the
    listener's clock); `slot_m` is its slot in the formation frame (N, E m from V0)."""

    id: int
    state: MeasuredState
    plan: np.ndarray
    age_s: float
    slot_m: tuple[float, float]


@dataclass(frozen=True)
class Agent:
    """Who a law flies: vehicle `id`, its `leader` (0: V0, the reference) and the offset it keeps from
    it, d = q_leader - q_self (N, E m); `slot_m` its place in the formation frame (N, E m from V0);
    `slots` every vehicle's slot, by id (for laws on relative positions)."""

    id: int
    leader: int
    offset_m: tuple[float, float]
    slot_m: tuple[float, float]
    slots: dict[int, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class AttitudeCommand:
    """An attitude or body rates with a collective thrust, flown in place of the velocity (PX4's OFFBOARD
    SET_ATTITUDE_TARGET): euler_rad (roll, pitch, yaw, rad) or, when None, rates_frd_rad_s (body FRD rad/s);
    thrust 0..1 of full (PX4's normalised thrust)."""

    thrust: float
    euler_rad: tuple[float, float, float] | None = None
    rates_frd_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class Command:
    """What a law commands for the next period.

    velocity_ne_m_s: horizontal velocity (NED m/s). yaw_rad: heading (rad; NaN keeps the vehicle's).
    down_m: altitude as down in the shared frame (m; None: the reference's, at mission time).
    plan: what it publishes to its neighbours (rows x 2 floats in the law's own coordinates; None:
    nothing). estimated_error_m: the formation error the law acts on (N, E m, for the log; None:
    the daemon's slot error). solve_ms: the law's own solver time (ms). failed: its solver failed and
    it flies a fallback (counted; the agent goes on). attitude: fly this attitude (or rates) and thrust
    instead of the velocity and altitude (a dialect that cannot refuses it, and the law is stopped).
    """

    velocity_ne_m_s: tuple[float, float]
    yaw_rad: float = math.nan
    down_m: float | None = None
    plan: np.ndarray | None = None
    estimated_error_m: tuple[float, float] | None = None
    solve_ms: float = 0.0
    failed: bool = False
    attitude: AttitudeCommand | None = None


class FormationLaw(Protocol):
    """One vehicle's formation law (the module docstring has the contract).

    Settings: the dataclass its settings table builds. table: the scenario table its settings come
    from. period_s: its period (s). needs_heading: whether it reads its vehicle's heading (the daemon
    asks for ATTITUDE only then).
    """

    Settings: ClassVar[type]
    table: ClassVar[str]
    period_s: float
    needs_heading: bool

    def step(
        self, t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour], reference: Reference | None
    ) -> Command: ...

    def hold(self) -> None: ...


@dataclass(frozen=True)
class NoSettings:
    """A law without settings: its table must be empty."""


class Law:
    """A base for laws: no settings, a 10 Hz period, no heading, nothing to reset on hold."""

    Settings: ClassVar[type] = NoSettings
    table: ClassVar[str] = "law"
    needs_heading: ClassVar[bool] = False
    period_s: float = 0.1

    def __init__(self, agent: Agent, settings: Any) -> None:
        self.agent = agent
        self.settings = settings

    def hold(self) -> None:
        pass


def pad_plan(plan: np.ndarray, horizon: int) -> np.ndarray:
    """A plan of exactly `horizon` rows: cut, or extended by repeating its last move (zeros if empty)."""
    plan = np.asarray(plan, dtype=float).reshape(-1, 2)
    if len(plan) >= horizon:
        return plan[:horizon]
    last = plan[-1:] if len(plan) else np.zeros((1, 2))
    return np.vstack([plan, np.repeat(last, horizon - len(plan), axis=0)])
