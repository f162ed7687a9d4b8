"""One episode: a scenario flown in lockstep as `mavfleet run` flies it (the same fleet, seeds, daemon and MAVLink
links), with the environment's agents flying envs.env_law.EnvLaw and the other vehicles their scenario's law.

The episode starts when the mission does (every agent's law called for the first time, after boot, arming and
take-off); each `advance()` then sets the agents' commands, sends them at once (the daemon's setpoint path) and
steps the fleet until every agent's law was called again, one agent period later. What an agent observes comes from
those calls; the reward and the ends come from the ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from mavfleet.formation.daemon import FormationDaemon
from mavfleet.formation.law import Command, MeasuredState, NoSettings
from mavfleet.formation.laws import LawChoice
from mavfleet.formation.plans import LocalPlanBus
from mavfleet.formation.spec import MIN_SEPARATION_M
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.sitl.vehicle_setup import vehicle_seed
from mavfleet.tools.formation_run import PLAN_SEED, lockstep_fleet, open_clients
from mavfleet.tools.scenario import Scenario

from .env_law import EnvLaw
from .observation import ActionLevel

ENV_LAW = LawChoice("mavfleet.envs.env_law:EnvLaw", EnvLaw, NoSettings())
BOOT_LIMIT_S = 120.0  # simulated seconds for every agent to reach the mission's start before reset() gives up
ALOFT_M = 0.5  # a vehicle on the ground while the reference is this high (m) crashed
STEP_LIMIT_PERIODS = 3  # agent periods an advance() waits for every agent's next call before it ends the step


@dataclass(frozen=True)
class EnvSettings:
    """How an environment flies and scores its agents.

    observe_truth: each agent observes its true state instead of its estimate (a policy trained so cannot fly
    real vehicles as it learnt). action_level: what an action commands (envs.observation.ActionLevel: the velocity,
    the attitude and thrust, or the body rates and thrust). weights: (rho_x 1/m^2, rho_y 1/m^2, mu s^2/m^2) of the
    reward, the paper's J (eq. 21) negated, mu on the commanded velocity; None: the scenario law's where it has
    them, else (1, 1, 0.1). separation_m: two vehicles closer than this (truth, m) end the episode. end_penalty:
    what every agent loses when a separation or a crash ends it.
    """

    observe_truth: bool = False
    action_level: ActionLevel = ActionLevel.VELOCITY
    weights: tuple[float, float, float] | None = None
    separation_m: float = MIN_SEPARATION_M
    end_penalty: float = 100.0


@dataclass
class Outcome:
    """What one advance() left: per agent its true slot error (N, E m), and why the episode ended, if it did."""

    true_errors: dict[int, tuple[float, float]] = field(default_factory=dict)
    crashed: str | None = None  # "vehicles 1 and 2 0.8 m apart", "vehicle 2 on the ground", "vehicle 2 lost"
    mission_over: bool = False


class Episode:
    def __init__(self, scenario: Scenario, agents: list[int], settings: EnvSettings) -> None:
        formation = scenario.formation
        laws = {**formation.vehicle_laws, **dict.fromkeys(agents, ENV_LAW)}
        self.scenario = replace(scenario, formation=replace(formation, vehicle_laws=laws))
        self.formation = self.scenario.formation
        self.settings = settings
        self.agents = agents
        self.messages: list[str] = []
        sim = self.scenario.simulation.sim
        self.fleet = lockstep_fleet(self.scenario)
        self.clients = open_clients(self.scenario, self.fleet)
        bus = LocalPlanBus(sim.link_loss, vehicle_seed(sim.seed, PLAN_SEED))
        self.daemon = FormationDaemon(self.formation, self.clients, bus=bus, log=self.messages.append)
        self.runners = {r.spec.id: r for r in self.daemon.runners}
        self.laws: dict[int, EnvLaw] = {a: self.runners[a].law for a in agents}
        self.frame = LocalTangentPlane(self.formation.origin)
        self.tracks: dict[int, list[tuple[float, float]]] = {v.id: [] for v in self.formation.vehicles}
        self._now_s = 0.0
        self._airborne: set[int] = set()  # vehicles off the ground since the mission started
        self._events_seen = 0  # the world's contact events already looked at

    def start(self) -> None:
        """Boot, arm and take off: step until every agent's law has been called (the mission's start)."""
        while not all(law.calls for law in self.laws.values()):
            self._step_fleet()
            if self._now_s > BOOT_LIMIT_S or self.daemon.done:
                raise RuntimeError(f"the mission did not start within {BOOT_LIMIT_S:.0f} s of simulation time: "
                                   + "; ".join(self.messages[-5:]))  # fmt: skip

    def _step_fleet(self) -> None:
        self._now_s = self.fleet.step()
        self.daemon.poll(self._now_s)

    def truth_ned(self, vid: int, state=None) -> tuple[float, float, float]:
        """The vehicle's true position in the shared frame (NED m), from `state` (its TruthState) if given."""
        t = self.fleet.truth(vid) if state is None else state
        return self.frame.to_ned(t.lat_deg, t.lon_deg, t.alt_m)

    def advance(self, commands: dict[int, Command]) -> Outcome:
        """Fly the agents' commands for one agent period (see the module's docstring)."""
        for a, command in commands.items():
            law, runner = self.laws[a], self.runners[a]
            law.command = command
            if runner.phase == "flying" and law.inputs is not None:  # now, on the observation it answers
                self.daemon.fly_setpoint(runner, law.inputs.t_s, command)
        calls = {a: law.calls for a, law in self.laws.items()}
        limit_s = self._now_s + STEP_LIMIT_PERIODS * max(law.period_s for law in self.laws.values())
        flying = self._flying()
        while flying and any(self.laws[a].calls == calls[a] for a in flying):
            self._step_fleet()
            if self._now_s > limit_s or self.daemon.done:
                break
            flying = self._flying()
        states = {v.id: self.fleet.truth(v.id) for v in self.formation.vehicles}
        truth = {vid: self.truth_ned(vid, st) for vid, st in states.items()}
        for vid, track in self.tracks.items():
            track.append(truth[vid][:2])
        return self._outcome(states, truth)

    def _flying(self) -> list[int]:
        return [a for a in self.agents if self.runners[a].phase == "flying"]

    def _outcome(self, states: dict, truth: dict[int, tuple[float, float, float]]) -> Outcome:
        """Why the episode ends, if it does, and each agent's true slot error, from the vehicles' true `states` and
        their shared-frame positions `truth`."""
        out = Outcome()
        ids = sorted(truth)
        for i, a in enumerate(ids):
            for b in ids[i + 1 :]:
                d = math.dist(truth[a][:2], truth[b][:2])
                if d < self.settings.separation_m and out.crashed is None:
                    out.crashed = f"vehicles {a} and {b} {d:.2f} m apart"
        world = self.fleet.world
        if world is not None:  # the world's contact events since the last period: a crash ends the episode
            for event in world.events[self._events_seen :]:
                if event.crash and out.crashed is None:
                    out.crashed = f"vehicle {event.sysid} crashed into {event.other} at {event.closing_m_s:.1f} m/s"
            self._events_seen = len(world.events)
        for vid, runner in self.runners.items():
            on_ground = states[vid].on_ground
            if not on_ground:
                self._airborne.add(vid)
            if out.crashed is not None:
                continue
            if runner.phase == "lost":
                out.crashed = f"vehicle {vid} lost"
            elif runner.phase == "flying" and on_ground and vid in self._airborne and self._aloft(runner):
                out.crashed = f"vehicle {vid} on the ground in flight"  # down again where the reference is aloft
        for a in self.agents:
            out.true_errors[a] = self._true_error(a, truth)
        out.mission_over = not self._flying()
        return out

    def _aloft(self, runner) -> bool:
        """Whether the reference is higher than ALOFT_M at the runner's mission time (a vehicle there should be)."""
        (_, _, down), _ = self.formation.reference.sample(_mission_time(runner))
        return -down > ALOFT_M

    def _true_error(self, a: int, truth: dict[int, tuple[float, float, float]]) -> tuple[float, float]:
        """Eq. (24) from the ground truth: the agent's slot (the reference at its mission time plus its slot, or its
        leader's true position less d) less its true position (N, E m)."""
        runner, spec = self.runners[a], self.runners[a].spec
        n, e, _ = truth[a]
        if spec.leader == 0:
            (rn, re, _), _ = self.formation.reference.sample(_mission_time(runner))
            return (rn + runner.agent.slot_m[0] - n, re + runner.agent.slot_m[1] - e)
        ln, le, _ = truth[spec.leader]
        return (ln - spec.offset_m[0] - n, le - spec.offset_m[1] - e)

    def true_own(self, a: int) -> MeasuredState:
        """The agent's true state as a MeasuredState (EnvSettings.observe_truth)."""
        t = self.fleet.truth(a)
        n, e, d = self.truth_ned(a)
        vn, ve, _ = t.velocity_ned_m_s
        roll, pitch, yaw = t.euler_rad
        return MeasuredState(n, e, yaw, vn, ve, d, t.time_us, roll, pitch, tuple(t.rates_frd_rad_s))

    def close(self) -> None:
        self.fleet.close()


def default_weights(scenario: Scenario) -> tuple[float, float, float]:
    s = scenario.formation.law.settings
    return (getattr(s, "rho_x", 1.0), getattr(s, "rho_y", 1.0), getattr(s, "mu", 0.1))


def _mission_time(runner) -> float:
    """The runner's mission time (s), 0 before the mission has one."""
    return runner.mission_time_s if math.isfinite(runner.mission_time_s) else 0.0
