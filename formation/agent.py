"""What an ND-MPC agent knows of its leader: the virtual leader V0 (the reference) and the observer of a real one.

Every ND-MPC agent follows a leader: V1's is the virtual V0 (`VirtualLeader`), whose state is the
reference and whose plan is the reference's next moves; every other vehicle's is a vehicle, seen
through `LeaderObserver`. States are in the shared frame: x north, y east (m), theta heading (rad).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from mavfleet.formation.law import Configuration
from mavfleet.formation.reference import Reference


class MoveModel(Protocol):
    """How a law's plans move a configuration (the ND-MPC laws, formation.mpc_laws)."""

    ts_s: float

    def advance(self, config: Configuration, move: np.ndarray) -> Configuration: ...

    def reference_plan(self, reference: Reference, t_s: float) -> np.ndarray: ...


class VirtualLeader:
    """V0, the virtual leader of V1: the reference's state, plan and altitude at mission time."""

    def __init__(self, reference: Reference, law: MoveModel) -> None:
        self.reference = reference
        self.law = law

    def state(self, t_s: float) -> Configuration:
        """V0's configuration (x, y m, theta rad: along the leg flown or next flown) at mission time t_s."""
        pos = self.reference.sample(t_s)[0]
        return (pos[0], pos[1], self.reference.heading(t_s))

    def plan(self, t_s: float) -> np.ndarray:
        """V0's next moves from t_s, in the law's move coordinates."""
        return self.law.reference_plan(self.reference, t_s)

    def altitude(self, t_s: float) -> tuple[float, float]:
        """The formation's altitude at mission time t_s: down (m, shared frame) and its rate (m/s)."""
        pos, vel = self.reference.sample(t_s)
        return pos[2], vel[2]


class LeaderObserver:
    """The leader as a follower sees it: its measured state blended with where its own plan took it.

    Each fresh message, the previous estimate is advanced along the leader's previous plan by the
    time since (the moves it said it would make), then moved `gain` of the way to the measured
    state (gain 1: the measurement as it is). The plan carries what the leader commands itself,
    the measurement what really happened (a kick, a gust), at a time constant of
    -Ts / ln(1 - gain). Positions m, heading rad (taken as measured).
    """

    def __init__(self, gain: float, law: MoveModel) -> None:
        self.gain = gain
        self.law = law
        self._last: tuple[Configuration, np.ndarray, int] | None = None

    def update(self, measured: Configuration, plan: np.ndarray, time_us: int) -> Configuration:
        """The leader's (x, y, theta) at time_us (its own clock, us) from its measured state and plan."""
        estimate = measured
        if self._last is not None and self.gain < 1.0:
            state, last_plan, last_us = self._last
            steps = max(0, min(round((time_us - last_us) * 1e-6 / self.law.ts_s), len(last_plan)))
            for move in last_plan[:steps]:
                state = self.law.advance(state, move)
            g = self.gain
            estimate = (state[0] + g * (measured[0] - state[0]), state[1] + g * (measured[1] - state[1]), measured[2])
        self._last = (estimate, np.asarray(plan), time_us)
        return estimate

    def reset(self) -> None:
        self._last = None
