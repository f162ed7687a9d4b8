"""A consensus formation law: first-order consensus on slot offsets, with velocity and acceleration limits.

Each agent i keeps its slot s_i (formation frame, N E m from V0) and hears its neighbours j with
their slots s_j. With positions p (shared frame, m) the law is the first-order consensus with a
time-varying reference of Ren (W. Ren, "Multi-vehicle consensus with a time-varying reference
state", Systems & Control Letters 56 (2007) 474-483; W. Ren and R. W. Beard, "Distributed Consensus
in Multi-vehicle Cooperative Control", Springer 2008, ch. 3 and 7) on the offsets xi_i = p_i - s_i:

    v_i = v_ff - k_ref (xi_i - p_V0) - k mean_j (xi_i - xi_j)

where v_ff is V0's velocity (taken preview_s ahead, for the vehicle's velocity lag) for an agent
that has the reference (its leader is V0; k_ref pulls it to its slot) and the mean of its
neighbours' velocities for one that has not (it follows the group). The consensus term is the mean
over the neighbours heard (the row-normalised Laplacian), so the loop gain does not grow with the
number of neighbours. A neighbour's position is brought to now by its published velocity times the
age of the message. The command is then limited to v_max_m_s (its norm) and its change to
a_max_m_s2 x Ts. It publishes no plan: the neighbours' states are all it uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from mavfleet.formation.law import Agent, Command, Law, MeasuredState, Neighbour
from mavfleet.formation.reference import Reference
from mavfleet.logs.spec_checks import is_number


@dataclass(frozen=True)
class ConsensusSettings:
    """ts_s: the agent's period (s). gain_1_s: k, the consensus gain on each neighbour's offset error (1/s).
    reference_gain_1_s: k_ref, the pull toward its slot about V0 for an agent that has the reference (1/s).
    v_max_m_s: the bound on the commanded horizontal speed (m/s). a_max_m_s2: the bound on its change (m/s^2).
    preview_s: V0's velocity is fed forward from this far ahead (s): a vehicle whose velocity lags its command
    by a first-order tau flies V0's velocity of now when commanded the one tau ahead (0: no preview)."""

    ts_s: float = 0.1
    gain_1_s: float = 0.5
    reference_gain_1_s: float = 1.0
    v_max_m_s: float = 3.0
    a_max_m_s2: float = 3.0
    preview_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("ts_s", "v_max_m_s", "a_max_m_s2"):
            v = getattr(self, name)
            if not (is_number(v) and v > 0):
                raise ValueError(f"consensus.{name} = {v!r}: must be a finite number > 0")
        for name in ("gain_1_s", "reference_gain_1_s", "preview_s"):
            v = getattr(self, name)
            if not (is_number(v) and v >= 0):
                raise ValueError(f"consensus.{name} = {v!r}: must be a finite number >= 0")
        if self.gain_1_s * self.ts_s > 0.5 or self.reference_gain_1_s * self.ts_s > 0.5:
            raise ValueError(f"consensus.gain_1_s, consensus.reference_gain_1_s: at most {0.5 / self.ts_s:g} 1/s "
                             f"at ts_s = {self.ts_s:g} s (beyond it the sampled law oscillates)")  # fmt: skip


class ConsensusLaw(Law):
    """First-order consensus on slot offsets (module docstring), one instance per agent."""

    Settings: ClassVar[type] = ConsensusSettings
    table: ClassVar[str] = "consensus"

    def __init__(self, agent: Agent, settings: ConsensusSettings) -> None:
        super().__init__(agent, settings)
        self.period_s = settings.ts_s
        self.slot = np.array(agent.slot_m, dtype=float)
        self.command = np.zeros(2)  # the last command (NED m/s)

    def step(
        self, t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour], reference: Reference | None
    ) -> Command:
        s = self.settings
        xi = np.array([own.x_m, own.y_m]) - self.slot
        pull = np.zeros(2)
        velocities = []
        for n in neighbours.values():
            v = np.array([n.state.vx_m_s, n.state.vy_m_s])
            p = np.array([n.state.x_m, n.state.y_m]) + v * max(0.0, n.age_s)
            pull += xi - (p - np.asarray(n.slot_m))
            velocities.append(v)
        command = -s.gain_1_s * pull / max(1, len(velocities))
        error = None
        if reference is not None:
            pos = reference.sample(t_s)[0]
            ahead = reference.sample(t_s + s.preview_s)[1]
            to_slot = np.array(pos[:2]) - xi
            command += np.array(ahead[:2]) + s.reference_gain_1_s * to_slot
            error = (float(to_slot[0]), float(to_slot[1]))
        elif velocities:
            command += np.mean(velocities, axis=0)
        self.command = self._limited(command)
        return Command((float(self.command[0]), float(self.command[1])), estimated_error_m=error)

    def _limited(self, command: np.ndarray) -> np.ndarray:
        """The command within v_max (its norm) and within a_max x Ts of the last one."""
        s = self.settings
        step = command - self.command
        du = s.a_max_m_s2 * s.ts_s
        if (n := math.hypot(*step)) > du:
            command = self.command + step * (du / n)
        if (n := math.hypot(*command)) > s.v_max_m_s:
            command = command * (s.v_max_m_s / n)
        return command

    def hold(self) -> None:
        self.command = np.zeros(2)
