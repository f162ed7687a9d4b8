"""The formation daemon: flies a formation (FormationSpec) with one agent per vehicle, over standard MAVLink.

For each vehicle it runs in this process, the daemon waits for heartbeat, GPS_GLOBAL_ORIGIN and
LOCAL_POSITION_NED, asks for the telemetry it needs, streams a hold setpoint, switches to
OFFBOARD and arms (as PX4 requires: setpoints first), then reports READY on the plan bus. The
agent of V1 (leader 0) starts the mission when every agent of the formation is READY and ticks
at Ts on its vehicle's clock; every other agent ticks when its leader's plan arrives, so the
tree runs leaders first in one process and with one message of latency across processes.
At the end every vehicle lands (NAV_LAND) and is done when disarmed.

Every tick starts from what the vehicle reports (LOCAL_POSITION_NED, ATTITUDE), mapped into the
shared frame: the MPC's initial state is the measured one, an agent publishes its measured state
and its predicted moves, and V1 runs the same MPC against the virtual V0 (the reference). The
command is a horizontal velocity with the formation's altitude (the reference's, at mission time).

`poll(now_s)` never blocks: `now_s` is the daemon's clock for timeouts and retries (the wall
clock in live runs, simulation time in lockstep runs). Vehicle time comes from the vehicles.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mavfleet.formation.agent import LeaderObserver, VirtualLeader
from mavfleet.formation.law import FormationLaw, MeasuredState, Move
from mavfleet.formation.laws import build_law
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
STREAMS_HZ = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
}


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


def spec_offset(spec: VehicleSpec) -> tuple[float, float]:
    """The offset d = q_leader - q_self a vehicle's law keeps (N, E m): none from V0, the reference itself."""
    return (0.0, 0.0) if spec.leader == 0 else spec.offset_m


def _offboard_failsafe(c: VehicleClient) -> bool:
    """The vehicle left OFFBOARD for its offboard-loss failsafe (its STATUSTEXT says so), not for a geofence,
    a battery failsafe or a pilot: only that one the daemon undoes."""
    return any("offboard" in t.lower() and "lost" in t.lower() for t in c.texts[-3:])


def _accepted(ack) -> bool:
    """An ACK that means done or doing: ACCEPTED, or IN_PROGRESS."""
    return ack is not None and ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS)


@dataclass
class AgentRunner:
    """One vehicle this process flies: its client, its agent and where it is in the flight."""

    spec: VehicleSpec
    client: VehicleClient
    law: FormationLaw
    virtual: VirtualLeader  # the reference: V1's leader, and everyone's altitude
    leader_seen: LeaderObserver | None = None  # the leader's state, measured and predicted (followers)
    phase: str = "connecting"
    offset_ned_m: tuple[float, float, float] | None = None  # shared = local + offset
    next_tick_ms: int | None = None
    phase_since_s: float = math.nan
    last_retry_s: float = -math.inf
    hold_ned_m: tuple[float, float, float] | None = None
    hold_mission_time_s: float = 0.0
    hold_since_ms: int = 0
    warned_waiting: bool = False
    status: int = 0
    t0_ms: int | None = None  # vehicle time of mission start (V1's agents only)
    mission_time_s: float = math.nan
    last_leader_time_us: int = -1
    streams_requested_s: float = -math.inf
    last_reengage_s: float = -math.inf  # when OFFBOARD was last asked for again after the vehicle left it
    reengaged: int = 0
    last_tick_ms: int = -(10**9)  # a follower's last MPC tick, vehicle time
    coast_due_ms: int | None = None  # a follower's own-clock deadline: no fresh plan by then, tick on the last one
    coasted: int = 0  # ticks flown on a leader plan that did not come (lost or late)
    started: bool = False
    ticks: int = 0
    solve_failures: int = 0
    solve_ms: list[float] = field(default_factory=list)

    # -- frames ---------------------------------------------------------------------------------
    def shared(self) -> tuple[float, float, float, float, float, float, float, float, float, float]:
        """x, y, theta, z, vx, vy, vz, ax, ay, az in the shared frame, as measured (acceleration not: 0)."""
        p, v, o = self.client.local.position_ned_m, self.client.local.velocity_ned_m_s, self.offset_ned_m
        return (p[0] + o[0], p[1] + o[1], self.client.local.yaw_rad, p[2] + o[2], v[0], v[1], v[2], 0.0, 0.0, 0.0)

    def measured(self) -> MeasuredState:
        s = self.shared()
        return MeasuredState(s[0], s[1], s[2], s[4], s[5])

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
    ) -> None:
        """connect_timeout_s: how long (s) a vehicle may stay without a HEARTBEAT before the daemon gives up on it."""
        self.spec = spec
        self.connect_timeout_s = connect_timeout_s
        self.bus = bus if bus is not None else LocalPlanBus()
        self.log = log
        self.record = record
        self.frame = LocalTangentPlane(spec.origin)
        self.runners: list[AgentRunner] = []
        for vehicle in spec.order():
            if vehicle.id not in clients:
                continue
            law = build_law(spec.law, spec_offset(vehicle))
            virtual = VirtualLeader(spec.reference, law)
            seen = LeaderObserver(spec.daemon.leader_filter_gain, law) if vehicle.leader else None
            self.runners.append(AgentRunner(vehicle, clients[vehicle.id], law, virtual, seen))
        if not self.runners:
            raise FormationError("none of the formation's vehicles is run by this daemon")
        self.ts_ms = round(spec.law.ts_s * 1000)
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
        c = r.client
        if r.phase == "offboard":
            if c.offboard:
                self._enter(r, "arming", now_s)
            elif self._retry_due(r, now_s) and now_s - r.phase_since_s >= 0.5:  # setpoints stream first
                c.set_offboard()
        elif r.phase == "arming":
            if c.armed:
                self.log(f"vehicle {r.spec.id}: armed in OFFBOARD, ready")
                r.status = READY
                self._enter(r, "ready", now_s)
            elif self._retry_due(r, now_s):
                c.arm()
        elif r.phase in ("ready", "flying", "holding") and c.armed and not c.offboard and _offboard_failsafe(c):
            self._reengage(r, now_s)
        elif r.phase == "landing":
            self._landing(r, now_s)

    def _connect(self, r: AgentRunner, now_s: float) -> None:
        """Connected once the vehicle has a heartbeat, its GPS origin and a position: its frame is then known."""
        c = r.client
        if c.origin is not None and c.has_position and now_s - c.heartbeat_at_s < 3.0:
            r.offset_ned_m = self.frame.to_ned(c.origin.lat_deg, c.origin.lon_deg, c.origin.alt_m)
            self._request_streams(r, now_s)
            self.log(f"vehicle {r.spec.id} ({c.url}): connected, origin {r.offset_ned_m[0]:+.2f} N "
                     f"{r.offset_ned_m[1]:+.2f} E {r.offset_ned_m[2]:+.2f} D m in the shared frame")  # fmt: skip
            r.next_tick_ms = c.local.time_boot_ms
            self._enter(r, "offboard", now_s)
        elif now_s - c.heartbeat_at_s < 3.0 and c.origin is None and self._retry_due(r, now_s):
            c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)  # PX4 sends it on change only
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
        """The vehicle left OFFBOARD (its failsafe: the setpoint stream paused over a lossy link, or a pilot
        switched): the setpoints still stream, so ask for OFFBOARD again, as a MAVSDK client would."""
        if now_s - r.last_reengage_s < RETRY_S:
            return
        if r.last_reengage_s == -math.inf or now_s - r.last_reengage_s > 5.0:
            self.log(f"vehicle {r.spec.id}: left OFFBOARD (mode {r.client.custom_mode:#x}), asking for it again")
        r.last_reengage_s = now_s
        r.reengaged += 1
        r.client.set_offboard()

    def _landing(self, r: AgentRunner, now_s: float) -> None:
        """Done once disarmed; NAV_LAND asked again while it is not accepted."""
        c = r.client
        if not c.armed:
            self.log(f"vehicle {r.spec.id}: landed and disarmed")
            r.status = DONE
            self._enter(r, "done", now_s)
        elif self._retry_due(r, now_s, LANDING_TIMEOUT_S) and not _accepted(c.acks.get(M.MAV_CMD_NAV_LAND)):
            ack = c.acks.get(M.MAV_CMD_NAV_LAND)
            if ack is not None:  # refused (DENIED, TEMPORARILY_REJECTED...): say so, and ask again
                self.log(f"vehicle {r.spec.id}: NAV_LAND refused (result {ack.result}), asking again")
            c.land()

    def _request_streams(self, r: AgentRunner, now_s: float) -> None:
        r.streams_requested_s = now_s
        for msg_id, hz in STREAMS_HZ.items():
            if msg_id != M.MAVLINK_MSG_ID_ATTITUDE or r.law.needs_heading:
                r.client.set_message_interval(msg_id, hz)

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
                                 f"(missing {', '.join(missing)})")  # fmt: skip
        if not r.warned_waiting:
            r.warned_waiting = True
            self.log(f"vehicle {r.spec.id} ({c.url}): answers, waiting for {', '.join(missing)} (GPS fix?)")

    # -- ticks ------------------------------------------------------------------------------------
    def _tick_if_due(self, r: AgentRunner, now_s: float) -> None:
        if r.phase in ("connecting", "done", "lost"):
            return
        if r.spec.leader == 0:
            if r.client.local.time_boot_ms >= r.next_tick_ms:
                r.next_tick_ms += self.ts_ms * max(1, 1 + (r.client.local.time_boot_ms - r.next_tick_ms) // self.ts_ms)
                self._tick_reference(r, now_s)
            return
        leader = self.bus.latest.get(r.spec.leader)
        fresh = leader is not None and leader.time_us != r.last_leader_time_us
        silent = now_s - self.bus.received_at.get(r.spec.leader, -math.inf) > self.spec.daemon.leader_timeout_s
        if r.started and r.phase == "flying" and (silent or (leader is not None and leader.status & (LOST | HOLDING))):
            self._hold(r, now_s, "lost" if silent or leader.status & LOST else "holding")
        now_ms = r.client.local.time_boot_ms
        spaced = now_ms >= r.last_tick_ms + self.ts_ms // 2  # never two ticks within half a period
        if fresh and spaced:
            r.last_leader_time_us = leader.time_us
            r.last_tick_ms = now_ms
            r.coast_due_ms = now_ms + self.ts_ms + self.ts_ms // 5
            self._tick_follower(r, leader, now_s)
        elif r.phase == "flying" and leader is not None and r.coast_due_ms is not None and now_ms >= r.coast_due_ms:
            # the leader's plan for this tick was lost (or is late): fly on its latest one, brought to now
            # along its own predicted moves, rather than skip the tick (ND-MPC's use of the neighbour's plan)
            r.last_leader_time_us = leader.time_us
            r.last_tick_ms = now_ms
            r.coast_due_ms += self.ts_ms
            r.coasted += 1
            self._tick_follower(r, leader, now_s)
        if r.phase != "flying" and r.client.local.time_boot_ms >= r.next_tick_ms:  # before, holding, landing
            r.next_tick_ms = r.client.local.time_boot_ms + self.ts_ms
            self._stream_hold(r, now_s)
            if r.phase == "holding" and self._hold_over(r):
                self._land(r, now_s)

    def _publish(self, r: AgentRunner, plan: np.ndarray, now_s: float) -> None:
        """The agent's measured state and its predicted moves: what ND-MPC exchanges."""
        msg = PlanMessage(r.spec.id, r.time_us, r.status, r.mission_time_s, r.shared(), plan)
        self.bus.publish(msg, now_s)

    def _stream_hold(self, r: AgentRunner, now_s: float) -> None:
        """Before the mission, a setpoint where the vehicle stands (it stays down, armed); when its
        leader is lost, the point where it was."""
        if not r.started:
            s = r.shared()
            r.hold_ned_m = (s[0], s[1], s[3])
        if r.phase != "landing":
            r.client.position_velocity(r.to_local(r.hold_ned_m), (0.0, 0.0, 0.0), math.nan)
        self._publish(r, np.zeros((r.law.horizon, 2)), now_s)

    def _status(self, vehicle_id: int) -> int:
        for r in self.runners:
            if r.spec.id == vehicle_id:
                return r.status
        m = self.bus.latest.get(vehicle_id)
        return m.status if m is not None else 0

    def _everyone_ready(self) -> bool:
        statuses = [self._status(v.id) for v in self.spec.vehicles]
        return all(s & READY and not s & (LOST | DONE) for s in statuses)

    def _tick_reference(self, r: AgentRunner, now_s: float) -> None:
        """V1's tick on its own clock: the MPC against V0, the reference at mission time."""
        if r.t0_ms is None:
            if r.phase == "ready" and self._everyone_ready():
                r.t0_ms = r.client.local.time_boot_ms
                r.started = True
                self.log(f"vehicle {r.spec.id}: all {len(self.spec.vehicles)} vehicles ready, mission starts")
                self._enter(r, "flying", now_s)
            else:
                self._stream_hold(r, now_s)
                return
        t = (r.client.local.time_boot_ms - r.t0_ms) / 1000.0
        r.mission_time_s = t
        if r.phase == "flying" and t >= self.spec.duration_s:
            self._land(r, now_s)
        if r.phase != "flying":
            r.ticks += 1
            self._publish(r, np.zeros((r.law.horizon, 2)), now_s)
            return
        v0 = r.virtual
        self._fly(r, v0.state(t), v0.plan(t), t, now_s)

    def _tick_follower(self, r: AgentRunner, leader: PlanMessage, now_s: float) -> None:
        """One MPC tick on the leader's fresh plan; outside the flight the own-clock hold stream speaks for it."""
        r.mission_time_s = leader.mission_time_s
        if not r.started and leader.status & FLYING and r.phase == "ready":
            r.started = True
            self._enter(r, "flying", now_s)
        if r.phase != "flying":
            return
        if not leader.status & FLYING:
            self._land(r, now_s)
            return
        state, plan, late_s = self._leader_now(r, leader)
        state = r.leader_seen.update(state, plan, r.time_us)
        self._fly(r, state, plan, leader.mission_time_s + late_s, now_s)

    def _leader_now(self, r: AgentRunner, leader: PlanMessage) -> tuple[tuple, np.ndarray, float]:
        """The leader's state and plan brought to this vehicle's time along the leader's own plan.

        A plan from another process arrives a tick or so late; the leader has moved on by the moves
        it predicted for that time. Returns (x, y, theta), the remaining plan and the delay (s).
        """
        late_s = max(0.0, (r.time_us - leader.time_us) * 1e-6)
        steps = min(round(late_s / r.law.ts_s), len(leader.plan))
        state = tuple(leader.state[:3])
        for move in leader.plan[:steps]:
            state = r.law.advance(state, move)
        return state, np.asarray(leader.plan)[steps:], late_s

    def _fly(self, r: AgentRunner, leader: tuple, leader_plan: np.ndarray, t: float, now_s: float) -> None:
        """Solve from the vehicle's measured state, command the first velocity at the formation's altitude."""
        own = r.measured()
        move: Move = r.law.step(own, leader[:3], leader_plan)
        if move.failed:
            r.solve_failures += 1
            self.log(f"vehicle {r.spec.id}: tick {r.law.ticks} (mission {t:.1f} s): "
                     f"solver failed, flying the shifted previous plan")  # fmt: skip
        vn, ve = move.velocity_ne_m_s
        down, vz = r.virtual.altitude(t)
        r.client.velocity_altitude((vn, ve, vz), r.to_local((0.0, 0.0, down))[2], move.yaw_rad)
        r.status = READY | FLYING
        r.ticks += 1
        r.solve_ms.append(move.solve_ms)
        offset = spec_offset(r.spec)
        error = (leader[0] - own.x_m - offset[0], leader[1] - own.y_m - offset[1])
        self._log_tick(r, error, move.velocity_ne_m_s, move.solve_ms)
        self._publish(r, move.plan, now_s)

    def _hold(self, r: AgentRunner, now_s: float, why: str) -> None:
        s = r.shared()
        r.hold_ned_m = (s[0], s[1], s[3])
        r.hold_mission_time_s = r.mission_time_s if math.isfinite(r.mission_time_s) else 0.0
        r.hold_since_ms = r.client.local.time_boot_ms
        r.status = READY | HOLDING
        r.law.hold()
        if r.leader_seen is not None:
            r.leader_seen.reset()
        self.log(f"vehicle {r.spec.id}: leader {r.spec.leader} {why}, holding position")
        self._enter(r, "holding", now_s)

    def _hold_over(self, r: AgentRunner) -> bool:
        """A follower holding for a lost leader lands when the mission would have ended (vehicle time)."""
        held_s = (r.client.local.time_boot_ms - r.hold_since_ms) / 1000.0
        return held_s >= self.spec.duration_s - r.hold_mission_time_s

    def _land(self, r: AgentRunner, now_s: float) -> None:
        self.log(f"vehicle {r.spec.id}: mission over, landing")
        r.status = READY
        r.client.land()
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
