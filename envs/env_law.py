"""The formation law an environment's agent flies: it keeps what the daemon gives it each period (the inputs of
the observation) and returns the command the environment last set, so the policy's action goes to the vehicle over
MAVLink along the daemon's own path (formation.daemon: setpoint, plan exchange, tick log)."""

from __future__ import annotations

from dataclasses import dataclass

from mavfleet.formation.law import Command, Law, MeasuredState, Neighbour
from mavfleet.formation.reference import Reference


@dataclass
class LawInputs:
    """What the daemon gave the law at its latest call (formation.law's contract)."""

    t_s: float
    own: MeasuredState
    neighbours: dict[int, Neighbour]
    reference: Reference | None


class EnvLaw(Law):
    table = "env"  # no settings: the environment sets the command
    needs_heading = True  # the daemon asks for ATTITUDE: the observation holds the attitude and rates

    def __init__(self, agent, settings) -> None:
        super().__init__(agent, settings)
        self.command = Command((0.0, 0.0))  # hover until the first action
        self.inputs: LawInputs | None = None
        self.calls = 0

    def step(self, t_s, own, neighbours, reference) -> Command:
        self.inputs = LawInputs(t_s, own, neighbours, reference)
        self.calls += 1
        return self.command

    def hold(self) -> None:
        self.command = Command((0.0, 0.0))
