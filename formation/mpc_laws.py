"""The ND-MPC formation laws of section 4.5: holonomic (eq. 13) and unicycle (eqs. 3-12).

Each solves eq. (21) every tick from its vehicle's measured state (position, velocity, heading from
its telemetry, in the shared frame), its leader's state and its leader's predicted moves, and
publishes its own predicted moves from there: the loop is closed on what the vehicles did. Both
learn the velocity their vehicle gets beyond its command (MpcSettings.bias_gain, offset-free MPC).
They implement mavfleet.formation.law.FormationLaw, with their settings from the scenario's [mpc] table.

An agent whose leader is V0 tracks the reference (with its offset: a slot in the formation frame);
any other tracks its leader as it hears it: the leader's published state brought to now along the
leader's own plan (the information is `age_s` old), blended with where that plan said it would be
(LeaderObserver, DaemonSettings.leader_filter_gain).
"""

from __future__ import annotations

import math
import time
from itertools import pairwise
from typing import ClassVar

import numpy as np

from mavfleet.formation.agent import LeaderObserver, VirtualLeader
from mavfleet.formation.holonomic_mpc import HolonomicMpc
from mavfleet.formation.law import Agent, Command, Configuration, Law, MeasuredState, Neighbour, pad_plan
from mavfleet.formation.mpc_settings import HolonomicMpcSettings, MpcSettings, UnicycleMpcSettings
from mavfleet.formation.reference import Reference
from mavfleet.formation.unicycle_mpc import UnicycleMpc
from mavfleet.formation.velocity_response import VelocityResponse


class MpcLaw(Law):
    """What both laws share: the leader as heard, the plan's padding, the velocity bias, the solve's timing
    and failures."""

    Settings: ClassVar[type[MpcSettings]] = MpcSettings
    table: ClassVar[str] = "mpc"

    def __init__(self, agent: Agent, settings: MpcSettings) -> None:
        super().__init__(agent, settings)
        self.horizon = settings.horizon
        self.ts_s = self.period_s = settings.ts_s
        self.offset = np.array(agent.offset_m, dtype=float)
        self.leader_seen = LeaderObserver(settings.leader_filter_gain, self) if agent.leader else None
        self.u_prev = np.zeros(2)  # the last command applied, in the solver's units
        self.bias = np.zeros(2)  # velocity (NED m/s) the vehicle gets beyond its command
        self._predicted_v: np.ndarray | None = None  # the velocity the model expects at the next tick
        self.ticks = 0
        self.solver = self._build_solver()

    def _build_solver(self) -> HolonomicMpc | UnicycleMpc:
        raise NotImplementedError

    def _solve(self, own: MeasuredState, leader: Configuration, lead: np.ndarray, v0: np.ndarray):
        """(commands, plan, velocity NE m/s, yaw rad, the velocity predicted for the next tick)."""
        raise NotImplementedError

    def step(
        self, t_s: float, own: MeasuredState, neighbours: dict[int, Neighbour], reference: Reference | None
    ) -> Command:
        if self.agent.leader == 0:
            v0 = VirtualLeader(reference, self)
            return self.track(own, v0.state(t_s), v0.plan(t_s))
        state, plan = self._leader_now(neighbours[self.agent.leader])
        return self.track(own, self.leader_seen.update(state, plan, own.time_us), plan)

    def _leader_now(self, leader: Neighbour) -> tuple[Configuration, np.ndarray]:
        """The leader's state and plan brought to now along the leader's own plan: a plan from another
        process arrives a tick or so late, and the leader has moved on by the moves it predicted."""
        steps = min(round(max(0.0, leader.age_s) / self.ts_s), len(leader.plan))
        state = leader.state.configuration
        for move in leader.plan[:steps]:
            state = self.advance(state, move)
        return state, np.asarray(leader.plan)[steps:]

    def track(self, own: MeasuredState, leader: Configuration, leader_plan: np.ndarray) -> Command:
        """One solve of eq. (21) against the leader's configuration and plan (horizon x 2, padded if short)."""
        lead = pad_plan(leader_plan, self.horizon)
        failures = self.solver.failures
        t0 = time.perf_counter()
        v0 = np.array([own.vx_m_s, own.vy_m_s])
        self._learn_bias(v0)
        commands, plan, velocity, yaw, self._predicted_v = self._solve(own, leader, lead, v0)
        solve_ms = (time.perf_counter() - t0) * 1e3
        self.u_prev = commands[0].copy()
        self.ticks += 1
        failed = self.solver.failures > failures
        error = (leader[0] - own.x_m - self.offset[0], leader[1] - own.y_m - self.offset[1])
        return Command((float(velocity[0]), float(velocity[1])), float(yaw), None, plan, error, solve_ms, failed)

    def _learn_bias(self, v_measured: np.ndarray) -> None:
        """Offset-free MPC: move the bias by bias_gain of what the model missed since the last tick."""
        if self._predicted_v is not None:
            self.bias = self.bias + self.settings.bias_gain * (v_measured - self._predicted_v)

    def hold(self) -> None:
        self.u_prev = np.zeros(2)
        self._predicted_v = None
        if self.leader_seen is not None:
            self.leader_seen.reset()

    def advance(self, config: Configuration, move: np.ndarray) -> Configuration:
        """A configuration after one move of a plan of this law."""
        raise NotImplementedError

    def reference_plan(self, reference: Reference, t_s: float) -> np.ndarray:
        """V0's plan at mission time t_s: the reference's next moves in this law's move coordinates."""
        raise NotImplementedError


class HolonomicMpcLaw(MpcLaw):
    """Eq. (13): moves are displacements (N, E m per Ts); the command is a velocity, heading kept."""

    Settings = HolonomicMpcSettings

    def __init__(self, agent: Agent, settings: HolonomicMpcSettings) -> None:
        super().__init__(agent, settings)
        self.identifier = (
            VelocityResponse(settings.ts_s, settings.velocity_lag_s, settings.identify_min_samples)
            if settings.identify_response
            else None
        )

    def _build_solver(self) -> HolonomicMpc:
        return HolonomicMpc(self.settings)

    def response(self) -> np.ndarray | None:
        """The response the prediction uses when it is identified: (pole, tau s, gain) per axis (N, E)."""
        if self.identifier is None:
            return None
        tau, gain = self.identifier.response()
        pole = np.exp(-self.ts_s / tau)
        return np.concatenate([pole, tau, gain])

    def _solve(self, own, leader, lead, v0):
        a, ts = self.settings.lag_pole, self.ts_s
        d = np.array([leader[0] - own.x_m, leader[1] - own.y_m])
        response = self.response()
        commands = self.solver.solve(d, self.offset, lead, self.u_prev, v0, self.bias, self._extra(own), response)
        plan = self.solver.predicted_moves(commands, v0, self.bias, response)
        velocity = (commands[0, 0] / ts, commands[0, 1] / ts)
        if response is None:
            predicted_v = a * v0 + (1 - a) * (np.asarray(velocity) + self.bias)
        else:
            pole, gain = response[0:2], response[4:6]
            predicted_v = pole * v0 + (1 - pole) * (gain * np.asarray(velocity) + self.bias)
            self.identifier.update(own.time_us, v0, np.asarray(velocity))
        return commands, plan, velocity, float("nan"), predicted_v

    def hold(self) -> None:
        super().hold()
        if self.identifier is not None:
            self.identifier.reset()

    def note(self) -> str | None:
        """What it identified of its vehicle, for the run's report (None when it does not identify)."""
        if self.identifier is None:
            return None
        tau, gain = self.identifier.response()
        held = "identified" if self.identifier.ready else f"not identified (prior {self.settings.velocity_lag_s} s)"
        return (f"velocity response {held}: tau {tau[0]:.2f}/{tau[1]:.2f} s, gain {gain[0]:.2f}/{gain[1]:.2f} "
                f"(N/E, {self.identifier.samples[0]}/{self.identifier.samples[1]} informative ticks)")  # fmt: skip

    def _extra(self, own: MeasuredState) -> np.ndarray | None:
        """The parameters of a subclass's added constraints (none here)."""
        return None

    def advance(self, config: Configuration, move: np.ndarray) -> Configuration:
        x, y, theta = config[:3]
        return (x + move[0], y + move[1], theta, *config[3:])

    def reference_plan(self, reference: Reference, t_s: float) -> np.ndarray:
        return np.asarray(reference.plan(t_s, self.horizon, self.ts_s))


class UnicycleMpcLaw(MpcLaw):
    """Eqs. (3)-(12): moves are (forward v Ts m, turn omega Ts rad); the command is a velocity along the
    heading and the heading it turns to."""

    Settings = UnicycleMpcSettings
    needs_heading = True

    def __init__(self, agent: Agent, settings: UnicycleMpcSettings) -> None:
        super().__init__(agent, settings)
        self.offset_theta = 0.0  # the heading offset to the leader (rad): the formation flies one heading

    def _build_solver(self) -> UnicycleMpc:
        return UnicycleMpc(self.settings)

    def _solve(self, own, leader, lead, v0):
        a, ts = self.settings.lag_pole, self.ts_s
        c, s = math.cos(own.theta_rad), math.sin(own.theta_rad)
        speed0 = own.vx_m_s * c + own.vy_m_s * s  # measured speed along the heading
        offset = (*self.offset, self.offset_theta)
        commands = self.solver.solve(own.configuration, leader, offset, lead, self.u_prev, speed0)
        plan = self.solver.predicted_moves(commands, speed0)
        v, w = commands[0] / ts
        predicted_v = (a * speed0 + (1 - a) * v) * np.array([c, s])
        return commands, plan, (v * c, v * s), own.theta_rad + w * ts, predicted_v

    def advance(self, config: Configuration, move: np.ndarray) -> Configuration:
        x, y, theta = config[:3]
        return (x + math.cos(theta) * move[0], y + math.sin(theta) * move[0], theta + move[1], *config[3:])

    def reference_plan(self, reference: Reference, t_s: float) -> np.ndarray:
        moves = reference.plan(t_s, self.horizon, self.ts_s)
        headings = [reference.heading(t_s + h * self.ts_s) for h in range(self.horizon + 1)]
        turns = [float(np.angle(np.exp(1j * (b - a)))) for a, b in pairwise(headings)]
        return np.asarray([(np.hypot(*m), w) for m, w in zip(moves, turns, strict=True)])
