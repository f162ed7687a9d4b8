"""The formation daemon: flies a formation (FormationSpec) with one agent per vehicle, over standard MAVLink.

For each vehicle it runs in this process, the daemon waits for heartbeat, GPS_GLOBAL_ORIGIN and
LOCAL_POSITION_NED, asks for the telemetry it needs, and sets the vehicle up in its autopilot's dialect
(formation.dialects, by HEARTBEAT's autopilot; a fleet may mix them): PX4 streams a hold setpoint, switches
to OFFBOARD and arms (setpoints first, as PX4 requires); ArduPilot Copter switches to GUIDED, arms and takes
off to the mission's starting height. It then reports READY on the plan bus. The
root's agent (the first vehicle whose leader is V0) starts the mission when every agent of the
formation is READY; every agent whose leader is V0 ticks at its law's period on its vehicle's clock,
and every other agent ticks when its leader's plan arrives, so a tree runs leaders first in one
process and with one message of latency across processes. At the end every vehicle lands
(PX4: NAV_LAND; ArduPilot: LAND mode) and is done when disarmed.

Every tick calls the vehicle's formation law (formation.law) with what the vehicle reports
(LOCAL_POSITION_NED, ATTITUDE) mapped into the shared frame, what it hears of its neighbours on the
plan bus (their published states and plans, with their age) and the reference when its leader is V0;
the agent publishes its measured state and the law's plan. The command is a horizontal velocity with
the law's altitude (by default the reference's, at mission time). A law that raises, returns a bad
command or (`live`) overruns its period OVERRUN_TICKS times in a row makes its vehicle hold; its
followers hold with it and everyone else flies on.

`poll(now_s)` never blocks: `now_s` is the daemon's clock for timeouts and retries (the wall
clock in live runs, simulation time in lockstep runs). Vehicle time comes from the vehicles.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.formation.dialects import Dialect, dialect_for
from mavfleet.formation.law import Agent, AttitudeCommand, Command, FormationLaw, MeasuredState, Neighbour
from mavfleet.formation.plans import DONE, FLYING, HOLDING, LOST, READY, LocalPlanBus, PlanMessage, UdpPlanBus
from mavfleet.formation.spec import FormationSpec, VehicleSpec
from mavfleet.formation.vehicle_client import VehicleClient
from mavfleet.logs.geodesy import LocalTangentPlane

M = mavlink
CONNECT_TIMEOUT_S = 10.0
ORIGIN_TIMEOUT_S = 60.0
TELEMETRY_TIMEOUT_S = 1.0
RETRY_S = 1.0
SETUP_TIMEOUT_S = 30.0
LANDING_TIMEOUT_S = 300.0  # from any height the fleet flies at
STREAMS_REFRESH_S = 5.0  # the stream rates are asked for again this often (idempotent)
OVERRUN_TICKS = 3  # a law over its period this many ticks in a row (live runs) is stopped
MAV_SEVERITY_CRITICAL = 2
SAME_CLOCK_S = 0.25  # two vehicles whose stamps agree with the daemon-clock age this well keep one clock
STREAMS_HZ = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
}
TAKEOFF_REACHED_M = 0.5  # a vehicle that takes off itself is ready this close to its take-off height
MIN_TAKEOFF_M = 1.0
GROUND_HOLD_BELOW_M = 0.5  # before the mission the hold setpoint is this far under the vehicle (NED down)
TICK_PHASE_STEP_MS = round(1000 / STREAMS_HZ[M.MAVLINK_MSG_ID_LOCAL_POSITION_NED])  # a telemetry period


class FormationError(RuntimeError):
    """The formation cannot go on; the message names the vehicle and its URL."""


@dataclass
class TickRecord:
    """One agent tick, for the log: shared-frame state (m, m/s), estimated formation error, command.

    estimated_error_m is eq. (24) on the vehicles' own estimates (what the agent acts on), not
    the formation error: that comes from ground truth (mavfleet.logs.analysis).
    """

    vehicle: int
    time_us: int
    mission_time_s: float
    position_ned_m: tuple[float, float, float]
    estimated_error_m: tuple[float, float]
    command_ne_m_s: tuple[float, float]
    solve_ms: float
    status: int


def _accepted(ack) -> bool:
    """An ACK that means done or doing: ACCEPTED, or IN_PROGRESS."""
    return ack is not None and ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)


@dataclass
class AgentRunner:
    """One vehicle this process flies: its client, its agent and where it is in the flight."""

    spec: VehicleSpec
    client: VehicleClient
    law: FormationLaw
    agent: Agent
    law_name: str
    ts_ms: int  # the law's period (ms)
    phase: str = "connecting"
    dialect: Dialect | None = None  # the vehicle's autopilot's (formation.dialects), from its first heartbeat
    takeoff_down_m: float = math.nan  # a vehicle that takes off itself (ArduPilot): to this local down (m)
    offset_ned_m: tuple[float, float, float] | None = None  # shared = local + offset
    next_tick_ms: int | None = None
    phase_since_s: float = math.nan
    last_retry_s: float = -math.inf
    hold_ned_m: tuple[float, float, float] | None = None
    hold_mission_time_s: float = 0.0
    hold_since_ms: int = 0
    warned_waiting: bool = False
    status: int = 0
    t0_ms: int | None = None  # vehicle time of mission start (agents whose leader is V0)
    mission_time_s: float = math.nan
    last_leader_time_us: int = -1
    streams_requested_s: float = -math.inf
    stopped: set[int] = field(default_factory=set)  # the messages asked not to be streamed, each asked once
    last_reengage_s: float = -math.inf  # when OFFBOARD was last asked for again after the vehicle left it
    reengaged: int = 0
    last_tick_ms: int = -(10**9)  # a follower's last MPC tick, vehicle time
    coast_due_ms: int | None = None  # a follower's own-clock deadline: no fresh plan by then, tick on the last one
    coasted: int = 0  # ticks flown on a leader plan that did not come (lost or late)
    started: bool = False
    ticks: int = 0
    solve_failures: int = 0
    solve_ms: list[float] = field(default_factory=list)
    overruns: int = 0  # ticks in a row the law ran over its period
    law_fault: str = ""  # why its law was stopped

    # -- frames ---------------------------------------------------------------------------------
    def shared(self) -> tuple[float, float, float, float, float, float, float, float, float, float]:
        """x, y, theta, z, vx, vy, vz, ax, ay, az in the shared frame, as measured (acceleration not: 0)."""
        p, v, o = self.client.local.position_ned_m, self.client.local.velocity_ned_m_s, self.offset_ned_m
        return (p[0] + o[0], p[1] + o[1], self.client.local.yaw_rad, p[2] + o[2], v[0], v[1], v[2], 0.0, 0.0, 0.0)

    def measured(self) -> MeasuredState:
        s, local = self.shared(), self.client.local
        return MeasuredState(s[0], s[1], s[2], s[4], s[5], s[3], self.time_us, local.roll_rad, local.pitch_rad,
                             local.rates_frd_rad_s)  # fmt: skip

    def to_local(self, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        o = self.offset_ned_m
        return (pos[0] - o[0], pos[1] - o[1], pos[2] - o[2])

    @property
    def time_us(self) -> int:
        return self.client.local.time_boot_ms * 1000


class FormationDaemon:
    def __init__(
        self,
        spec: FormationSpec,
        clients: dict[int, VehicleClient],
        bus: LocalPlanBus | UdpPlanBus | None = None,
        log: Callable[[str], None] = print,
        record: Callable[[TickRecord], None] | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
        event: Callable[[int, int, int, str], None] | None = None,
        live: bool = False,
    ) -> None:
        """connect_timeout_s: how long (s) a vehicle may stay without a HEARTBEAT before the daemon gives up on it.
        event(time_us, sysid, severity, text): where a law's failure is recorded (McapRecorder.event). live: the
        wall clock paces the run, so a law that overruns its period is stopped (in lockstep its time costs speed
        only, and judging it would make a seed's flight depend on the machine)."""
        self.spec = spec
        self.connect_timeout_s = connect_timeout_s
        self.bus = bus if bus is not None else LocalPlanBus()
        self.log = log
        self.record = record
        self.event = event
        self.live = live
        self.frame = LocalTangentPlane(spec.origin)
        self.runners: list[AgentRunner] = []
        for vehicle in spec.order():
            if vehicle.id not in clients:
                continue
            choice, agent = spec.law_of(vehicle.id), spec.agent(vehicle.id)
            law = choice.build(agent)
            ts_ms = round(law.period_s * 1000)
            self.runners.append(AgentRunner(vehicle, clients[vehicle.id], law, agent, choice.name, ts_ms))
        if not self.runners:
            raise FormationError("none of the formation's vehicles is run by this daemon")
        self.started_s: float | None = None
        self.done = False

    # -- the loop -----------------------------------------------------------------------------
    def poll(self, now_s: float) -> bool:
        """Read every link, advance every vehicle's flight, tick agents due; True when all are done."""
        if self.started_s is None:
            self.started_s = now_s
        for r in self.runners:
            r.client.poll(now_s)
        for r in self.runners:
            self._advance(r, now_s)
        self.bus.poll(now_s)
        for r in self.runners:
            self._tick_if_due(r, now_s)
        self.done = all(r.phase in ("done", "lost") for r in self.runners)
        return self.done

    def _enter(self, r: AgentRunner, phase: str, now_s: float) -> None:
        r.phase, r.phase_since_s, r.last_retry_s = phase, now_s, -math.inf

    def _retry_due(self, r: AgentRunner, now_s: float, limit_s: float = SETUP_TIMEOUT_S) -> bool:
        if now_s - r.phase_since_s > limit_s:
            texts = "; ".join(r.client.texts[-3:]) or "no reason given"
            raise FormationError(
                f"vehicle {r.spec.id} ({r.client.url}): {r.phase} failed for {limit_s:.0f} s ({texts})"
            )
        if now_s - r.last_retry_s >= RETRY_S:
            r.last_retry_s = now_s
            return True
        return False

    def _advance(self, r: AgentRunner, now_s: float) -> None:
        """The vehicle's flight one step on: connect, OFFBOARD, arm, watch it fly, land."""
        if math.isnan(r.phase_since_s):
            r.phase_since_s = now_s
        if r.phase == "connecting":
            self._connect(r, now_s)
            return
        if r.phase in ("done", "lost"):
            return
        if now_s - r.streams_requested_s >= STREAMS_REFRESH_S:
            self._request_streams(r, now_s)  # again: a request lost on the link would leave the rate low
        if self._lost(r, now_s):
            return
        c, d = r.client, r.dialect
        if r.phase == "mode":
            if d.in_mode(c):
                self._enter(r, "arming", now_s)
            elif self._retry_due(r, now_s) and (not d.setpoints_before_mode or now_s - r.phase_since_s >= 0.5):
                d.set_mode(c)  # PX4: once the setpoints stream
        elif r.phase == "arming":
            if c.armed and d.takes_off:
                self._take_off(r, now_s)
            elif c.armed:
                self.log(f"vehicle {r.spec.id}: armed in {d.mode_name}, ready")
                r.status = READY
                self._enter(r, "ready", now_s)
            elif d.mode_may_reset and not d.in_mode(c):
                self._enter(r, "mode", now_s)  # ArduCopter's boot put it back in STABILIZE: ask again
            elif self._retry_due(r, now_s):
                c.arm()
        elif r.phase == "takeoff":
            self._taking_off(r, now_s)
        elif r.phase in ("ready", "flying", "holding") and c.armed and not d.in_mode(c) and d.left_for_failsafe(c):
            self._reengage(r, now_s)
        elif r.phase == "landing":
            self._landing(r, now_s)

    def _connect(self, r: AgentRunner, now_s: float) -> None:
        """Connected once the vehicle has a heartbeat, its GPS origin and a position: its frame is then known. A
        vehicle that signs its frames, to a daemon without a key, would drop every command: an error at once; so is
        an autopilot the daemon has no dialect for."""
        c = r.client
        if c.signs and c.signing_key is None:
            raise FormationError(f"vehicle {r.spec.id} ({c.url}): {SIGNING_REQUIRED}")
        if r.dialect is None and c.autopilot is not None:
            dialect = dialect_for(c.autopilot, c.vehicle_type)
            if isinstance(dialect, str):
                raise FormationError(f"vehicle {r.spec.id} ({c.url}): {dialect}")
            r.dialect = dialect
        if r.dialect is None:
            pass  # no heartbeat yet
        elif c.origin is not None and c.has_position and now_s - c.heartbeat_at_s < 3.0:
            r.offset_ned_m = self.frame.to_ned(c.origin.lat_deg, c.origin.lon_deg, c.origin.alt_m)
            self._request_streams(r, now_s)
            self.log(f"vehicle {r.spec.id} ({c.url}): connected to {r.dialect.name}, origin {r.offset_ned_m[0]:+.2f} "
                     f"N {r.offset_ned_m[1]:+.2f} E {r.offset_ned_m[2]:+.2f} D m in the shared frame")  # fmt: skip
            r.next_tick_ms = c.local.time_boot_ms + self._phase_ms(r)
            self._enter(r, "mode", now_s)
        elif now_s - c.heartbeat_at_s < 3.0 and r.dialect.wants_request(c) and self._retry_due(r, now_s, math.inf):
            r.dialect.request_while_connecting(c)  # asked until it answers: _check_connecting says when to stop
        if r.phase == "connecting" and now_s - r.phase_since_s > self.connect_timeout_s:
            self._check_connecting(r, now_s)

    def _lost(self, r: AgentRunner, now_s: float) -> bool:
        """Out of the formation: silent, or disarmed during the mission; its followers hold."""
        c = r.client
        if now_s - c.telemetry_at_s > TELEMETRY_TIMEOUT_S:
            self.log(f"vehicle {r.spec.id} ({c.url}): lost, no telemetry for {TELEMETRY_TIMEOUT_S:.0f} s; "
                     f"its followers hold position")  # fmt: skip
        elif r.phase in ("flying", "holding") and not c.armed:
            # the vehicle stopped its motors during the mission: a crash (the failure detector), a failsafe
            # that landed it, a pilot: it is out of the formation, and its followers hold
            self.log(f"vehicle {r.spec.id}: disarmed during the mission ({c.last_alarm or 'no alarm from it'}); "
                     "out of the formation, its followers hold position")  # fmt: skip
        else:
            return False
        r.status = LOST
        self._enter(r, "lost", now_s)
        return True

    def _reengage(self, r: AgentRunner, now_s: float) -> None:
        """The vehicle left its mode for a failsafe the dialect undoes (PX4's offboard loss: the setpoint stream
        paused over a lossy link): the setpoints still stream, so ask for the mode again, as a MAVSDK client would."""
        if now_s - r.last_reengage_s < RETRY_S:
            return
        d = r.dialect
        if r.last_reengage_s == -math.inf or now_s - r.last_reengage_s > 5.0:
            self.log(f"vehicle {r.spec.id}: left {d.mode_name} ({d.mode_label(r.client)}), asking for it again")
        r.last_reengage_s = now_s
        r.reengaged += 1
        d.set_mode(r.client)

    def _take_off(self, r: AgentRunner, now_s: float) -> None:
        """Armed, a vehicle that takes off itself (ArduPilot) climbs at once (ArduCopter disarms an armed vehicle
        that does not take off, DISARM_DELAY) to the height of the reference's first leg's end (the take-off of a
        mission that starts on the ground), at least MIN_TAKEOFF_M; it then flies no lower until it lands (_fly):
        ArduCopter's GUIDED flown into the ground lands and takes no velocity up again."""
        c = r.client
        legs = self.spec.reference.legs
        first = legs[0].to_ned_m if legs else self.spec.reference.start
        height = max(MIN_TAKEOFF_M, c.local.position_ned_m[2] - r.to_local(first)[2])
        r.takeoff_down_m = c.local.position_ned_m[2] - height
        self.log(f"vehicle {r.spec.id}: armed in {r.dialect.mode_name}, taking off to {height:.1f} m")
        self._enter(r, "takeoff", now_s)
        r.last_retry_s = now_s
        r.dialect.takeoff(c, height)

    def _taking_off(self, r: AgentRunner, now_s: float) -> None:
        """Ready at the take-off height; the take-off asked again while it is refused, and the vehicle armed and put
        back in its mode if it disarmed or left it meanwhile."""
        c, d = r.client, r.dialect
        if abs(c.local.position_ned_m[2] - r.takeoff_down_m) < TAKEOFF_REACHED_M:
            s = r.shared()
            r.hold_ned_m = (s[0], s[1], s[3])
            self.log(f"vehicle {r.spec.id}: took off, ready")
            r.status = READY
            self._enter(r, "ready", now_s)
        elif not c.armed or not d.in_mode(c):
            self.log(f"vehicle {r.spec.id}: {'disarmed' if not c.armed else 'left ' + d.mode_name} before its "
                     f"take-off ({'; '.join(c.texts[-2:]) or 'no reason given'}), setting it up again")  # fmt: skip
            self._enter(r, "mode", now_s)
        elif self._retry_due(r, now_s) and not _accepted(c.acks.get(M.MAV_CMD_NAV_TAKEOFF)):
            ack = c.acks.get(M.MAV_CMD_NAV_TAKEOFF)
            if ack is not None:
                self.log(f"vehicle {r.spec.id}: NAV_TAKEOFF refused (result {ack.result}), asking again")
            d.takeoff(c, c.local.position_ned_m[2] - r.takeoff_down_m)

    def _landing(self, r: AgentRunner, now_s: float) -> None:
        """Done once disarmed; the landing (the dialect's: NAV_LAND, LAND mode) asked again while it is not taken."""
        c = r.client
        if not c.armed:
            self.log(f"vehicle {r.spec.id}: landed and disarmed")
            r.status = DONE
            self._enter(r, "done", now_s)
        elif self._retry_due(r, now_s, LANDING_TIMEOUT_S) and not r.dialect.is_landing(c):
            ack = c.acks.get(r.dialect.land_command)
            if ack is not None:  # refused (DENIED, TEMPORARILY_REJECTED...): say so, and ask again
                self.log(f"vehicle {r.spec.id}: landing refused (result {ack.result}), asking again")
            r.dialect.land(c)

    def _request_streams(self, r: AgentRunner, now_s: float) -> None:
        """The rates the agent reads its vehicle at; every other stream that came is stopped (interval -1, which
        PX4 and ArduPilot take), as it only loads the vehicle, the link and this process."""
        r.streams_requested_s = now_s
        wanted = {mid: hz for mid, hz in STREAMS_HZ.items() if mid != M.MAVLINK_MSG_ID_ATTITUDE or r.law.needs_heading}
        for msg_id, hz in wanted.items():
            r.client.set_message_interval(msg_id, hz)
        # once each (an EVENT is no stream, and the vehicle says so); ATTITUDE is read when the law needs it, and
        # otherwise left as the vehicle streams it
        for msg_id in sorted(r.client.take_unread() - r.stopped):
            r.client.stop_stream(msg_id)
            r.stopped.add(msg_id)

    def _phase_ms(self, r: AgentRunner) -> int:
        """When in its period an agent on its own clock ticks: the root at 0, the others spread over the period
        in steps of TICK_PHASE_STEP_MS (the telemetry's), so that a process flying many agents solves a few at a
        time rather than all of them on the same telemetry sample."""
        own_clock = [v.id for v in self.spec.order() if v.leader == 0 and v.id != self.spec.root]
        if r.spec.id not in own_clock:
            return 0
        steps = max(1, r.ts_ms // TICK_PHASE_STEP_MS)
        return (1 + own_clock.index(r.spec.id)) % steps * TICK_PHASE_STEP_MS

    def _check_connecting(self, r: AgentRunner, now_s: float) -> None:
        """No heartbeat within connect_timeout_s is an error; one that answers may take a minute for its GPS origin."""
        c = r.client
        missing = [
            what
            for what, ok in (
                ("HEARTBEAT", now_s - c.heartbeat_at_s < 3.0),
                ("GPS_GLOBAL_ORIGIN", c.origin is not None),
                ("LOCAL_POSITION_NED", c.has_position),
            )
            if not ok
        ]
        waited = now_s - r.phase_since_s
        if "HEARTBEAT" in missing or waited > ORIGIN_TIMEOUT_S:
            limit = self.connect_timeout_s if "HEARTBEAT" in missing else ORIGIN_TIMEOUT_S
            raise FormationError(f"vehicle {r.spec.id} ({c.url}): no answer within {limit:g} s "
                                 f"(missing {', '.join(missing)}){_other_autopilots(r.spec.id, c)}"
                                 f"{_bad_signatures(c)}")  # fmt: skip
        if not r.warned_waiting:
            r.warned_waiting = True
            self.log(f"vehicle {r.spec.id} ({c.url}): answers, waiting for {', '.join(missing)} (GPS fix?)")

    # -- ticks ------------------------------------------------------------------------------------
    def _tick_if_due(self, r: AgentRunner, now_s: float) -> None:
        if r.phase in ("connecting", "done", "lost"):
            return
        if r.spec.leader == 0:
            if r.client.local.time_boot_ms >= r.next_tick_ms:
                r.next_tick_ms += r.ts_ms * max(1, 1 + (r.client.local.time_boot_ms - r.next_tick_ms) // r.ts_ms)
                self._tick_reference(r, now_s)
            return
        leader = self.bus.latest.get(r.spec.leader)
        fresh = leader is not None and leader.time_us != r.last_leader_time_us
        silent = now_s - self.bus.received_at.get(r.spec.leader, -math.inf) > self.spec.daemon.leader_timeout_s
        if r.started and r.phase == "flying" and (silent or (leader is not None and leader.status & (LOST | HOLDING))):
            self._hold(r, now_s, "lost" if silent or leader.status & LOST else "holding")
        now_ms = r.client.local.time_boot_ms
        spaced = now_ms >= r.last_tick_ms + r.ts_ms // 2  # never two ticks within half a period
        if fresh and spaced:
            r.last_leader_time_us = leader.time_us
            r.last_tick_ms = now_ms
            r.coast_due_ms = now_ms + r.ts_ms + r.ts_ms // 5
            self._tick_follower(r, leader, now_s)
        elif r.phase == "flying" and leader is not None and r.coast_due_ms is not None and now_ms >= r.coast_due_ms:
            # the leader's plan for this tick was lost (or is late): fly on its latest one, brought to now
            # along its own predicted moves, rather than skip the tick (ND-MPC's use of the neighbour's plan)
            r.last_leader_time_us = leader.time_us
            r.last_tick_ms = now_ms
            r.coast_due_ms += r.ts_ms
            r.coasted += 1
            self._tick_follower(r, leader, now_s)
        if r.phase != "flying" and r.client.local.time_boot_ms >= r.next_tick_ms:  # before, holding, landing
            r.next_tick_ms = r.client.local.time_boot_ms + r.ts_ms
            self._stream_hold(r, now_s)
            if r.phase == "holding" and self._hold_over(r):
                self._land(r, now_s)

    def _publish(self, r: AgentRunner, plan: np.ndarray, now_s: float) -> None:
        """The agent's measured state and its law's plan: what the agents exchange."""
        msg = PlanMessage(r.spec.id, r.time_us, r.status, r.mission_time_s, r.shared(), plan)
        self.bus.publish(msg, now_s)

    def _no_plan(self, r: AgentRunner) -> np.ndarray:
        """What an agent publishes while it does not fly its law: a plan of zero moves."""
        return np.zeros((getattr(r.law, "horizon", 0), 2))

    def _stream_hold(self, r: AgentRunner, now_s: float) -> None:
        """Before the mission, a setpoint under where the vehicle stands, so that it stays down, armed: PX4
        starts its takeoff ramp in OFFBOARD on any setpoint above the vehicle's estimate, however little
        (mc_pos_control/MulticopterPositionControl.cpp, want_takeoff), and a setpoint at the estimate is
        above it half of the time with the estimate's noise; when its leader is lost, the point where it was."""
        takes_off = r.dialect.takes_off
        if not r.started and not takes_off:
            s = r.shared()
            r.hold_ned_m = (s[0], s[1], s[3] + GROUND_HOLD_BELOW_M)
        # a vehicle that takes off itself gets no setpoint before it has (one would replace its take-off), then its
        # hold where the take-off ended (_taking_off)
        if r.phase != "landing" and (not takes_off or r.phase in ("ready", "holding")):
            r.client.position_velocity(r.to_local(r.hold_ned_m), (0.0, 0.0, 0.0), math.nan)
        self._publish(r, self._no_plan(r), now_s)

    def _status(self, vehicle_id: int) -> int:
        for r in self.runners:
            if r.spec.id == vehicle_id:
                return r.status
        m = self.bus.latest.get(vehicle_id)
        return m.status if m is not None else 0

    def _everyone_ready(self) -> bool:
        statuses = [self._status(v.id) for v in self.spec.vehicles]
        return all(s & READY and not s & (LOST | DONE) for s in statuses)

    def _heard_age_s(self, r: AgentRunner, sender: int) -> float:
        """How old, at the agent's latest telemetry and on its vehicle's clock (s), what `sender` last published is
        (negative: published after that telemetry).

        Each vehicle counts from its own boot, so the two stamps compare only when the vehicles keep one clock
        (one fleet's). Otherwise the age is bridged: the daemon-clock time between the two arrivals, at the rate of
        the agent's vehicle clock. When the stamps' difference agrees with the bridged age within SAME_CLOCK_S the
        vehicles keep one clock and the stamps, exact, are taken (arrivals jitter by tens of ms in a busy fleet)."""
        stamped = (r.time_us - self.bus.latest[sender].time_us) * 1e-6
        bridged = (r.client.telemetry_at_s - self.bus.received_at[sender]) * r.client.clock.rate
        return stamped if abs(stamped - bridged) < SAME_CLOCK_S else bridged

    def _mission_start_ms(self, r: AgentRunner) -> int | None:
        """Vehicle time (ms) the mission started at for an agent whose leader is V0, once it has: the root
        starts it when everyone is ready; the others join it from the root's messages (its mission time,
        brought to the agent's latest telemetry by their age)."""
        now_ms = r.client.local.time_boot_ms
        if r.spec.id == self.spec.root:
            return now_ms if self._everyone_ready() else None
        root = self.bus.latest.get(self.spec.root)
        if root is None or not root.status & FLYING or not math.isfinite(root.mission_time_s):
            return None
        return now_ms - round((root.mission_time_s + self._heard_age_s(r, self.spec.root)) * 1000)

    def _tick_reference(self, r: AgentRunner, now_s: float) -> None:
        """A tick on the vehicle's own clock, for an agent whose leader is V0 (the reference at mission time)."""
        if r.t0_ms is None:
            start_ms = self._mission_start_ms(r) if r.phase == "ready" else None
            if start_ms is None:
                self._stream_hold(r, now_s)
                return
            r.t0_ms = start_ms
            r.started = True
            if r.spec.id == self.spec.root:
                self.log(f"vehicle {r.spec.id}: all {len(self.spec.vehicles)} vehicles ready, mission starts")
            self._enter(r, "flying", now_s)
        t = (r.client.local.time_boot_ms - r.t0_ms) / 1000.0
        r.mission_time_s = t
        if r.phase == "flying" and t >= self.spec.duration_s:
            self._land(r, now_s)
        if r.phase != "flying":
            r.ticks += 1
            if r.phase == "holding" and self._hold_over(r):
                self._land(r, now_s)
            elif r.phase == "holding":
                r.client.position_velocity(r.to_local(r.hold_ned_m), (0.0, 0.0, 0.0), math.nan)
            self._publish(r, self._no_plan(r), now_s)
            return
        self._fly(r, t, self.spec.reference, now_s)

    def _tick_follower(self, r: AgentRunner, leader: PlanMessage, now_s: float) -> None:
        """One tick on the leader's fresh plan; outside the flight the own-clock hold stream speaks for it."""
        r.mission_time_s = leader.mission_time_s
        if not r.started and leader.status & FLYING and r.phase == "ready":
            r.started = True
            self._enter(r, "flying", now_s)
        if r.phase != "flying":
            return
        if not leader.status & FLYING:
            self._land(r, now_s)
            return
        late_s = max(0.0, self._heard_age_s(r, r.spec.leader))
        self._fly(r, leader.mission_time_s + late_s, None, now_s)

    def _neighbours(self, r: AgentRunner, own: MeasuredState, now_s: float) -> dict[int, Neighbour]:
        """Who the agent hears, as they last published: its leader, its `neighbours` and those within
        comm_range_m; a vehicle silent for leader_timeout_s, lost or done is not heard."""
        spec = self.spec
        wanted = set(r.spec.neighbours) | ({r.spec.leader} if r.spec.leader else set())
        heard = {}
        for vid, m in self.bus.latest.items():
            if vid == r.spec.id or m.status & (LOST | DONE):
                continue
            if now_s - self.bus.received_at.get(vid, -math.inf) > spec.daemon.leader_timeout_s:
                continue
            st = m.state
            near = spec.comm_range_m and math.hypot(st[0] - own.x_m, st[1] - own.y_m) <= spec.comm_range_m
            if vid not in wanted and not near:
                continue
            state = MeasuredState(st[0], st[1], st[2], st[4], st[5], st[3], m.time_us)
            age_s = self._heard_age_s(r, vid)
            heard[vid] = Neighbour(vid, state, m.plan, age_s, r.agent.slots.get(vid, (0.0, 0.0)))
        return heard

    def _fly(self, r: AgentRunner, t: float, reference, now_s: float) -> None:
        """The law's command from the vehicle's measured state and what it hears, flown at the law's altitude."""
        own = r.measured()
        t0 = time.perf_counter()
        try:
            command = r.law.step(t, own, self._neighbours(r, own, now_s), reference)
            problem = command_problem(command)
            if problem is None and command.attitude is not None and not r.dialect.flies_attitude:
                problem = f"commanded an attitude, which the daemon does not fly on {r.dialect.name}"
        except Exception as exc:  # noqa: BLE001 - whatever a user's law raises, the formation flies on
            command, problem = None, f"raised {type(exc).__name__}: {exc}"
        elapsed_s = time.perf_counter() - t0
        r.overruns = r.overruns + 1 if self.live and elapsed_s > r.law.period_s else 0
        if problem is None and r.overruns >= OVERRUN_TICKS:
            problem = f"ran over its {r.law.period_s * 1e3:.0f} ms period {OVERRUN_TICKS} ticks in a row " \
                      f"(last {elapsed_s * 1e3:.0f} ms)"  # fmt: skip
        if problem is not None:
            self._law_failed(r, problem, now_s)
            return
        if command.failed:
            r.solve_failures += 1
            self.log(f"vehicle {r.spec.id}: tick {r.ticks + 1} (mission {t:.1f} s): "
                     f"solver failed, flying the shifted previous plan")  # fmt: skip
        pos = self.fly_setpoint(r, t, command)
        r.status = READY | FLYING
        r.ticks += 1
        r.solve_ms.append(command.solve_ms)
        error = command.estimated_error_m
        if error is None:  # the slot in the formation frame, where the reference is now
            slot = r.agent.slot_m
            error = (pos[0] + slot[0] - own.x_m, pos[1] + slot[1] - own.y_m)
        self._log_tick(r, error, command.velocity_ne_m_s, command.solve_ms)
        self._publish(r, command.plan if command.plan is not None else np.zeros((0, 2)), now_s)

    def fly_setpoint(self, r: AgentRunner, t: float, command: Command) -> tuple[float, float, float]:
        """The command's horizontal velocity at its altitude (the reference's at mission time `t` without one), or its
        attitude and thrust, to the vehicle, in its dialect; returns the reference's position at `t` (shared frame
        NED, m)."""
        vn, ve = command.velocity_ne_m_s
        pos, vel = self.spec.reference.sample(t)
        if command.attitude is not None:
            r.dialect.fly_attitude(r.client, command.attitude)
            return pos
        down, vz = (pos[2] if command.down_m is None else command.down_m), vel[2]
        local_down = r.to_local((0.0, 0.0, down))[2]
        if r.dialect.takes_off:  # no lower than its take-off until it lands (_take_off)
            local_down = min(local_down, r.takeoff_down_m)
        r.dialect.fly(r.client, (vn, ve, vz), local_down, command.yaw_rad)
        return pos

    def _law_failed(self, r: AgentRunner, problem: str, now_s: float) -> None:
        """The law is stopped for good: its vehicle holds where it is (its followers with it), the event
        is recorded, the rest flies on."""
        r.law_fault = f"law {r.law_name} {problem}"
        text = f"vehicle {r.spec.id}: {r.law_fault}: holding position"
        self.log(text)
        if self.event is not None:
            self.event(r.time_us, r.spec.id, MAV_SEVERITY_CRITICAL, f"Formation law {r.law_name} {problem}: holding")
        self._hold(r, now_s, None)

    def _hold(self, r: AgentRunner, now_s: float, why: str | None) -> None:
        """Hold where the vehicle is: its leader is `why` (lost, holding), or (None) its law was stopped."""
        s = r.shared()
        r.hold_ned_m = (s[0], s[1], s[3])
        r.hold_mission_time_s = r.mission_time_s if math.isfinite(r.mission_time_s) else 0.0
        r.hold_since_ms = r.client.local.time_boot_ms
        r.status = READY | HOLDING
        if why is not None:
            r.law.hold()
            self.log(f"vehicle {r.spec.id}: leader {r.spec.leader} {why}, holding position")
        self._enter(r, "holding", now_s)

    def _hold_over(self, r: AgentRunner) -> bool:
        """A follower holding for a lost leader lands when the mission would have ended (vehicle time)."""
        held_s = (r.client.local.time_boot_ms - r.hold_since_ms) / 1000.0
        return held_s >= self.spec.duration_s - r.hold_mission_time_s

    def _land(self, r: AgentRunner, now_s: float) -> None:
        self.log(f"vehicle {r.spec.id}: mission over, landing")
        note = getattr(r.law, "note", lambda: None)()  # what the law learnt of its vehicle, if it says
        if note:
            self.log(f"vehicle {r.spec.id}: {note}")
        r.status = READY
        r.dialect.land(r.client)
        self._enter(r, "landing", now_s)
        r.last_retry_s = now_s

    def _log_tick(self, r: AgentRunner, error, command, solve_ms: float) -> None:
        if self.record is not None:
            s = r.shared()
            self.record(
                TickRecord(r.spec.id, r.time_us, r.mission_time_s, (s[0], s[1], s[3]),
                           (float(error[0]), float(error[1])), (float(command[0]), float(command[1])),
                           solve_ms, r.status)
            )  # fmt: skip


def command_problem(command: object) -> str | None:
    """Why a law's return is not a command the daemon can fly, or None."""
    if not isinstance(command, Command):
        return f"returned {type(command).__name__}, not a Command"
    try:
        values = [float(v) for v in command.velocity_ne_m_s]
    except (TypeError, ValueError):
        return "returned a velocity that is not two numbers"
    if len(values) != 2:
        return f"returned a velocity of {len(values)} numbers, not 2 (north, east m/s)"
    extra = [] if command.down_m is None else [command.down_m]
    if not all(math.isfinite(v) for v in values + extra):
        return "returned a NaN or an infinity"
    if command.plan is not None:
        plan = np.asarray(command.plan, dtype=float)
        if plan.ndim != 2 or plan.shape[1] != 2 or not np.all(np.isfinite(plan)):
            return f"returned a plan of shape {plan.shape}, not rows x 2 finite numbers"
    return attitude_problem(command.attitude) if command.attitude is not None else None


def attitude_problem(a: object) -> str | None:
    """Why an AttitudeCommand cannot be flown, or None."""
    if not isinstance(a, AttitudeCommand):
        return f"returned an attitude of {type(a).__name__}, not an AttitudeCommand"
    if not (math.isfinite(a.thrust) and 0.0 <= a.thrust <= 1.0):
        return f"returned a thrust of {a.thrust!r}, outside [0, 1]"
    angles = list(a.rates_frd_rad_s) + list(a.euler_rad or ())
    if len(a.rates_frd_rad_s) != 3 or (a.euler_rad is not None and len(a.euler_rad) != 3):
        return "returned an attitude or rates that are not three numbers"
    if not all(math.isfinite(x) for x in angles):
        return "returned an attitude or rates with a NaN or an infinity"
    return None


SIGNING_REQUIRED = ("requires MAVLink signing: it signs its frames and drops unsigned ones (give --signing-key "
                    "with its key; `mavfleet sitl` says where a vehicle's key came from)")  # fmt: skip


def _bad_signatures(c: VehicleClient) -> str:
    """What to say when the vehicle's frames failed the signature check of the daemon's key."""
    if not c.bad_signatures:
        return ""
    return (f"; {c.bad_signatures} of its frames failed the signature check: it signs with another key than "
            "--signing-key's")  # fmt: skip


def _other_autopilots(vehicle_id: int, c: VehicleClient) -> str:
    """What to say when other autopilots than the one awaited answer on the link: a fleet started with another
    --first-instance, whose vehicle k is sysid first_instance + k (logs.ports)."""
    if not c.other_autopilots:
        return ""
    heard = sorted(c.other_autopilots)
    hint = ""
    if len(heard) == 1 and heard[0] >= vehicle_id:
        hint = f": a fleet started with --first-instance {heard[0] - vehicle_id}? give the daemon the same option"
    return (f"; heartbeats arrive there from sysid {', '.join(map(str, heard))}, not from sysid {c.sysid}"
            f"{hint}")  # fmt: skip
