"""Commander: arming, flight mode changes and failsafes, with PX4's rules, results and texts.

It follows PX4's src/modules/commander: Commander.cpp (arm, disarm, handle_command's results: a refused
arm, disarm or mode switch is TEMPORARILY_REJECTED), UserModeIntention.cpp (the user's intended mode apart
from the mode a failsafe flies; any mode accepted while disarmed; the mode to return to on disarm) and
HealthAndArmingChecks (what stops arming, said as "Preflight Fail: ..." and then "Arming denied: Resolve
system health failures first"). Every request answers with a Reply (a MAVLink MAV_RESULT and a reason);
every change and refusal is also an Event for the log and, unless internal, for STATUSTEXT.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from mavfleet.autopilot import navigator as nav
from mavfleet.autopilot.arming_checks import attitude_and_landing_failures, preflight_failures
from mavfleet.autopilot.arming_report import (
    CANNOT_TAKEOFF,
    HOME_POSITION,
    LOCAL_POSITION,
    MANUAL_CONTROL,
    MISSION,
    OFFBOARD_SIGNAL,
    VehicleState,
)
from mavfleet.autopilot.estimator import Estimate
from mavfleet.autopilot.events import ACCEPTED, ArmDisarmReason, CommandResult, Event, Px4Event, Reply, Severity
from mavfleet.autopilot.failsafes import Failsafes
from mavfleet.autopilot.failure_injection import INJECTABLE
from mavfleet.autopilot.geofence import Geofence
from mavfleet.autopilot.mathutil import NAN, Vec3, yaw_from_quat
from mavfleet.autopilot.mission import MissionItem
from mavfleet.autopilot.modes import NEEDS_MANUAL_CONTROL, NEEDS_POSITION, NOT_FLOWN, PREVENTS_ARMING, FlightMode
from mavfleet.autopilot.params import ParameterStore
from mavfleet.autopilot.setpoints import AttitudeSetpoint, RateSetpoint, RotorSetpoint, TrajectorySetpoint

OffboardSetpoint = TrajectorySetpoint | AttitudeSetpoint | RateSetpoint | RotorSetpoint
OFFBOARD_MIN_PERIOD_S = 0.5
DENIED_ARM = "Arming denied: Resolve system health failures first"  # Commander::arm, after the checks' texts
REJECT_TEXT_PERIOD_S = 1.0  # PX4's printRejectMode says a refused switch at most once a second


class CommanderStatus:
    """`mode` and `armed`, read from the `commander` an object flies by: the one definition of both for the
    autopilot, the MAVLink endpoint's view of it and the simulated vehicle."""

    commander: Commander

    @property
    def mode(self) -> FlightMode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed


class Commander:
    def __init__(self, params: ParameterStore) -> None:
        self.params = params
        self.armed = False
        self.mode = FlightMode.AUTO_LOITER  # the mode flown: the user's, or a failsafe's (PX4's nav_state)
        self.intended = FlightMode.AUTO_LOITER  # the user's intended mode (PX4's UserModeIntention)
        self._after_disarm = FlightMode.AUTO_LOITER  # the last intended mode that allows arming
        self._rejected_text_s = -math.inf
        self.task: nav.Task | None = None
        self.home: Vec3 | None = None  # local NED, set at arming
        self.motor_test_state: tuple[int, float, float] | None = None  # rotor, throttle 0..1, until (s)
        self.injected_failures: dict[int, tuple[int, int]] = {}  # FAILURE_UNIT -> (FAILURE_TYPE, instance)
        self.mission: list[MissionItem] = []
        self.mission_task: nav.MissionTask | None = None
        self.offboard_setpoint: OffboardSetpoint | None = None
        self.offboard_time_s = -math.inf
        self.failsafe: str | None = None  # the failsafe in effect, until a command takes over or disarm
        self.cruise_speed_m_s: float | None = None  # DO_CHANGE_SPEED; None: MPC_XY_CRUISE
        self.events: deque[Event] = deque(maxlen=1000)
        self.time_us = 0
        self._est: Estimate | None = None
        self._landed = True
        self._landed_since_s: float | None = None
        self._flew = False
        self._takeoff_alt = NAN
        self._mission_start = 0
        self.rally_points: list[Vec3] = []  # local NED: RTL goes to the nearest of these and home
        self.sticks: nav.Sticks | None = None  # the last MANUAL_CONTROL
        self.reboot_requested = False  # PREFLIGHT_REBOOT_SHUTDOWN: the vehicle restarts its flight software
        self.failsafes = Failsafes(self)
        self.origin_alt_m: Callable[[], float | None] = lambda: None  # AMSL altitude of local z = 0, for texts

    # -- inputs from the autopilot each tick ------------------------------------------------
    def observe(self, est: Estimate, landed: bool) -> None:
        """Latest estimate and land state; runs the automatic transitions and failsafes."""
        self.time_us = est.time_us
        self._est = est
        t = self.time_s
        if landed and not self._landed:
            if self.armed:  # as PX4's Commander::landDetectorUpdate, said only while armed
                self._event(Severity.INFO, "Landing detected", px4=Px4Event("commander_landing_detected"))
            self._landed_since_s = t
        elif not landed and self._landed and self.armed:
            self._event(Severity.INFO, "Takeoff detected", px4=Px4Event("commander_takeoff_detected"))
        self._landed = landed
        if not landed:
            self._landed_since_s = None
        if not landed:
            self._flew = True
        if self.armed and landed and self._landed_since_s is not None:
            timeout = self.params["COM_DISARM_LAND"] if self._flew else self.params["COM_DISARM_PRFLT"]
            if t - self._landed_since_s >= timeout:
                self._disarm_by(
                    ArmDisarmReason.AUTO_DISARM_LAND if self._flew else ArmDisarmReason.AUTO_DISARM_PREFLIGHT
                )
        if self.armed and self.mode is FlightMode.AUTO_TAKEOFF and self.task is not None and self.task.done:
            # Hold at the takeoff's own point, not where the vehicle is within the acceptance: PX4's Takeoff sets
            # the loiter item at its mission item (src/modules/navigator/takeoff.cpp)
            self._intend(FlightMode.AUTO_LOITER)
            self._switch(FlightMode.AUTO_LOITER, "takeoff complete", nav.HoldTask(self.task.end, self.task.yaw))
        task = self.mission_task
        if self.mode is FlightMode.AUTO_MISSION and task is not None and task.progress.finished and not task.said_end:
            # PX4's MissionBase: the end of the mission is said, and commander's checkForMissionUpdate holds there
            task.said_end = True
            self._event(Severity.INFO, "Mission finished, landed" if landed else "Mission finished, loitering")
            if self.armed and not landed:
                self._intend(FlightMode.AUTO_LOITER)
                self._switch(
                    FlightMode.AUTO_LOITER,
                    "mission finished",
                    nav.HoldTask(nav.stop_point(est, self.params["MPC_ACC_HOR"]), yaw_from_quat(est.quaternion)),
                )
        self.failsafes.check(est, landed, t)

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    @property
    def landed(self) -> bool:
        return self._landed

    # -- requests ----------------------------------------------------------------------------
    def arm(self, force: bool = False, by: ArmDisarmReason = ArmDisarmReason.COMMAND_EXTERNAL) -> Reply:
        """Arm in the mode selected, as PX4's Commander::arm: refused (TEMPORARILY_REJECTED) while a check fails,
        each failure said as "Preflight Fail: ..."; `force` skips the checks (PX4 honours it only from inside the
        autopilot: the MAVLink command service never forces)."""
        if self.armed:
            return ACCEPTED
        est = self._est
        if not force:
            failed = self.arming_failures()
            if failed:
                for reason in failed:
                    self._event(Severity.CRITICAL, f"Preflight Fail: {reason}")
                self._event(Severity.CRITICAL, DENIED_ARM)
                return Reply(CommandResult.TEMPORARILY_REJECTED, f"{DENIED_ARM} ({'; '.join(failed)})", reported=True)
        if est is None:
            return self._refuse(CommandResult.TEMPORARILY_REJECTED, "Arming denied: no estimate yet")
        self.armed = True
        self._flew = False
        self.home = est.position_ned_m
        self._landed_since_s = self.time_s  # the idle timeout also disarms a vehicle that never takes off
        self.task = self._task_for(self.mode, est)  # the mode selected flies on
        self._event(Severity.INFO, f"Armed by {by.text}", px4=Px4Event("commander_armed_by", (by,)))
        return ACCEPTED

    def preflight_failures(self) -> list[str]:
        """Reasons arming is unsafe in any mode now (empty when it is safe): autopilot.arming_checks."""
        return preflight_failures(self._est, self._landed, self.params)

    def arming_failures(self) -> list[str]:
        """Reasons arming is refused in the mode selected now, in PX4's words: the preflight checks, what the
        mode needs (ModeChecks::checkAndReport) and whether it allows arming at all."""
        out = self.preflight_failures()
        mode = self.mode
        if mode in PREVENTS_ARMING:
            out.append(CANNOT_TAKEOFF.message)
        out.extend(r for r in self.cannot_run(mode) if r not in out)
        if mode in NOT_FLOWN and not out:
            out.append(f"{mode.px4_name} mode is not simulated (no stick-to-attitude flight)")
        return out

    def arming_state(self) -> VehicleState:
        """What the health and arming-check report looks at (arming_report)."""
        est = self._est
        own = attitude_and_landing_failures(est, self._landed, self.params)  # the estimates are mode checks in PX4
        return VehicleState(
            armed=self.armed, mode=self.mode, attitude_valid=est is not None and est.attitude_valid,
            position_valid=est is not None and est.position_valid, has_mission=bool(self.mission),
            offboard_signal=self.offboard_stream_ok(), manual_control=self.sticks_fresh(),
            home_set=self.home is not None, other_preflight_failures=bool(own),
        )  # fmt: skip

    def cannot_run(self, mode: FlightMode) -> list[str]:
        """What `mode` needs and lacks now (empty: it can run), as PX4's ModeChecks clear its can_run bits."""
        est, out = self._est, []
        if mode in NEEDS_POSITION and (est is None or not est.position_valid):
            out.append(LOCAL_POSITION.message)
        if mode is FlightMode.AUTO_MISSION and not self.mission:
            out.append(MISSION.message)
        if mode is FlightMode.OFFBOARD and not self.offboard_stream_ok():
            out.append(OFFBOARD_SIGNAL.message)
        if mode in NEEDS_MANUAL_CONTROL and not self.sticks_fresh():
            out.append(MANUAL_CONTROL.message)
        if mode is FlightMode.AUTO_RTL and self.home is None:
            out.append(HOME_POSITION.message)
        return out

    def disarm(self, force: bool = False, by: ArmDisarmReason = ArmDisarmReason.COMMAND_EXTERNAL) -> Reply:
        if not self.armed:
            return ACCEPTED
        if not self._landed and not force:
            return self._refuse(CommandResult.TEMPORARILY_REJECTED, "Disarming denied: not landed")
        self._disarm_by(by)
        return ACCEPTED

    def set_mode(self, mode: FlightMode, say_refusal: bool = True) -> Reply:
        """A user's mode change, as PX4's UserModeIntention::change: always accepted while disarmed; in flight
        refused (TEMPORARILY_REJECTED, "Switching to <mode> is currently not available") when the mode cannot
        run or is not flown here. `say_refusal`: whether the refusal is said (PX4 says it for DO_SET_MODE only
        when a ground station, component 190, asked)."""
        if mode is FlightMode.AUTO_TAKEOFF:
            return self.takeoff()
        if self.armed and (self.cannot_run(mode) or mode in NOT_FLOWN):
            return self._reject_mode(mode, say_refusal)
        if mode is FlightMode.AUTO_MISSION and self.mission_task is not None and self.mission_task.progress.finished:
            self.mission_task = None
        self._intend(mode)
        self._switch(mode, "requested")
        self.failsafe = None
        return ACCEPTED

    def _reject_mode(self, mode: FlightMode, say: bool = True) -> Reply:
        """TEMPORARILY_REJECTED, said in PX4's words at most once a second; the Reply's reason adds what the
        mode lacks (PX4 tells that in its events)."""
        text = f"Switching to {mode.px4_name} is currently not available"
        lacks = self.cannot_run(mode) or [f"{mode.px4_name} mode is not simulated (no stick-to-attitude flight)"]
        if say and self.time_s - self._rejected_text_s > REJECT_TEXT_PERIOD_S:
            self._rejected_text_s = self.time_s
            self._event(Severity.CRITICAL, text)
        return Reply(CommandResult.TEMPORARILY_REJECTED, f"{text} ({'; '.join(lacks)})", reported=True)

    def _intend(self, mode: FlightMode) -> None:
        """The user's intended mode is now `mode`; disarming returns to it unless it forbids arming (PX4's
        _nav_state_after_disarming skips those and takeoff)."""
        self.intended = mode
        if mode not in PREVENTS_ARMING and mode is not FlightMode.AUTO_TAKEOFF:
            self._after_disarm = mode

    def set_sticks(self, x: float, y: float, z: float, r: float) -> None:
        """MANUAL_CONTROL, normalised: x, y, r in [-1, 1], z in [0, 1]."""
        clamp = lambda v, lo: max(lo, min(1.0, v if math.isfinite(v) else 0.0))  # noqa: E731
        self.sticks = nav.Sticks(clamp(x, -1.0), clamp(y, -1.0), clamp(z, 0.0), clamp(r, -1.0), self.time_s)

    def sticks_fresh(self) -> bool:
        return self.sticks is not None and self.time_s - self.sticks.time_s <= self.params["COM_RC_LOSS_T"]

    def takeoff(self, altitude_m: float = NAN) -> Reply:
        """AUTO.TAKEOFF to altitude_m above home (NaN: MIS_TAKEOFF_ALT, said as PX4's navigator says it). As PX4,
        accepted while disarmed too: the vehicle is then in Takeoff mode and climbs once armed."""
        if self.armed and not self._landed and self.mode is not FlightMode.AUTO_TAKEOFF:
            return self._refuse(CommandResult.DENIED, "Takeoff denied: already flying")
        if self.armed and self.cannot_run(FlightMode.AUTO_TAKEOFF):
            return self._reject_mode(FlightMode.AUTO_TAKEOFF)
        default = math.isnan(altitude_m)
        if default:
            altitude_m = self.params["MIS_TAKEOFF_ALT"]
        lo, hi = 0.5, 500.0
        if not lo <= altitude_m <= hi:
            return self._refuse(
                CommandResult.DENIED,
                f"Takeoff denied: altitude {altitude_m:g} m outside [{lo:g}, {hi:g}]",
            )
        if default:
            self._event(Severity.INFO, f"Using default takeoff altitude: {altitude_m:.1f} m")
        self._takeoff_alt = altitude_m
        self.intended = FlightMode.AUTO_TAKEOFF
        self.failsafe = None
        self._switch(FlightMode.AUTO_TAKEOFF, f"to {altitude_m:g} m")
        return ACCEPTED

    def crash(self, what: str) -> None:
        """The failure detector's verdict on an impact (in SITL the world reports it; a real vehicle's IMU
        would): motors stopped and disarmed at once, as PX4's failure detector does on a critical failure."""
        if not self.armed:
            return
        self._event(Severity.CRITICAL, f"Critical failure detected: crash ({what}), motors stopped")
        self._disarm_by(ArmDisarmReason.FAILURE_DETECTOR)

    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived (the data-link failsafe watches only once one has)."""
        self.failsafes.gcs_heartbeat(self.time_s)

    def set_geofence(self, fence: Geofence) -> None:
        self.failsafes.set_geofence(fence)

    def observe_battery(self, remaining: float) -> None:
        """The battery's remaining charge (0..1): its failsafe (Failsafes.observe_battery)."""
        self.failsafes.observe_battery(remaining)

    def failsafe_to(self, mode: FlightMode, why: str) -> None:
        """A failsafe's mode change: into `mode` with a fresh task, even if already in it (a hold holds here, not
        at a reposition's target), and `why` is the failsafe in effect until a command takes over."""
        self.failsafe = why
        self._switch(mode, why)

    def switch_mode(self, mode: FlightMode, why: str) -> None:
        """Into `mode` with a fresh task, the failsafe in effect unchanged."""
        self._switch(mode, why)

    def resume_intended(self, why: str) -> None:
        """A failsafe's condition cleared: back to the user's intended mode, as PX4 does when a failsafe whose
        clear condition is WhenConditionClears (the offboard mode fallback) clears."""
        self.failsafe = None
        self._switch(self.intended, why)

    def inject_failure(self, unit: int, kind: int, instance: int) -> Reply:
        """MAV_CMD_INJECT_FAILURE, as PX4: refused unless SYS_FAILURE_EN = 1; FAILURE_TYPE_OK clears it."""
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return self._refuse(CommandResult.DENIED, "Failure injection denied: SYS_FAILURE_EN is 0")
        if unit not in INJECTABLE or kind not in INJECTABLE[unit]:
            return self._refuse(CommandResult.UNSUPPORTED, f"Failure injection: unit {unit} type {kind} not simulated")
        if kind == 0:
            self.injected_failures.pop(unit, None)
            self._event(Severity.INFO, f"Failure injection: unit {unit} back to normal")
        else:
            self.injected_failures[unit] = (kind, instance)
            self._event(Severity.WARNING, f"Failure injected: unit {unit} type {kind} instance {instance}")
        return ACCEPTED

    def motor_test(self, index: int, throttle: float, duration_s: float) -> Reply:
        """Spin rotor `index` (0-based) at `throttle` (0..1) for duration_s, disarmed only (DO_MOTOR_TEST)."""
        if self.armed:
            return self._refuse(CommandResult.DENIED, "Motor test denied: armed")
        self.motor_test_state = (index, throttle, self.time_s + duration_s)
        return ACCEPTED

    def motor_test_command(self, rotors: int) -> list[float] | None:
        """The rotor commands of a motor test under way, else None."""
        state = self.motor_test_state
        if state is None or self.armed or self.time_s >= state[2]:
            self.motor_test_state = None
            return None
        out = [0.0] * rotors
        out[state[0]] = state[1]
        return out

    def request_reboot(self) -> Reply:
        """PREFLIGHT_REBOOT_SHUTDOWN param1 = 1: disarmed only, as PX4; done after the ACK has gone out."""
        if self.armed:
            return self._refuse(CommandResult.DENIED, "Reboot denied: armed")
        self.reboot_requested = True
        self._event(Severity.WARNING, "Rebooting the autopilot")
        return ACCEPTED

    def set_home(self, home_ned_m: Vec3) -> Reply:
        """Home (local NED m) for RTL and the relative altitudes, as DO_SET_HOME sets it."""
        self.home = tuple(home_ned_m)  # type: ignore[assignment]
        self._event(Severity.INFO, "Home position set")
        return ACCEPTED

    def set_mission(self, items: list[MissionItem]) -> Reply:
        if self.armed and self.mode is FlightMode.AUTO_MISSION:
            return self._refuse(CommandResult.TEMPORARILY_REJECTED, "Mission change denied while flying it")
        self.mission = list(items)
        self.mission_task = None
        return ACCEPTED

    def set_offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        self.offboard_setpoint = sp
        self.offboard_time_s = self.time_s

    def offboard_stream_ok(self) -> bool:
        """PX4's rule: OFFBOARD needs a setpoint stream faster than 2 Hz, i.e. one in the last 0.5 s."""
        return self.time_s - self.offboard_time_s <= OFFBOARD_MIN_PERIOD_S

    def reposition(self, target_ned_m: Vec3, speed_m_s: float | None = None) -> Reply:
        """Fly to a local point and hold there (MAV_CMD_DO_REPOSITION, MAVSDK goto_location). As PX4's navigator,
        a target outside the geofence (or GF_MAX_HOR_DIST / GF_MAX_VER_DIST) is not flown to: the vehicle holds
        where it is and says "Reposition is outside geofence" (the command is still ACCEPTED, by commander)."""
        est = self._est
        if not self.armed or est is None:
            return self._refuse(CommandResult.DENIED, "Reposition denied: not armed")
        if self._landed:
            return self._refuse(CommandResult.DENIED, "Reposition denied: landed (take off first)")
        yaw = yaw_from_quat(est.quaternion)
        self._intend(FlightMode.AUTO_LOITER)
        self.failsafe = None
        if self.failsafes.outside(target_ned_m) is not None:
            self._event(Severity.CRITICAL, "Reposition is outside geofence")
            self._switch(FlightMode.AUTO_LOITER, "reposition outside geofence")
            return ACCEPTED
        traj = nav.line(self.params, est.position_ned_m, target_ned_m, self.time_s, speed_m_s or self.cruise_speed_m_s)
        self._switch(FlightMode.AUTO_LOITER, "reposition", nav.LineTask(traj, yaw, self.params))
        self._event(Severity.INFO, "Reposition", internal=True)
        return ACCEPTED

    def change_speed(self, speed_m_s: float) -> Reply:
        if not (math.isfinite(speed_m_s) and 0.1 <= speed_m_s <= self.params["MPC_XY_VEL_MAX"]):
            return self._refuse(CommandResult.DENIED, f"Speed change denied: {speed_m_s!r} m/s out of range")
        self.cruise_speed_m_s = speed_m_s
        if isinstance(self.task, nav.MissionTask):
            self.task.cruise = speed_m_s
        return ACCEPTED

    def start_mission(self, first_item: int = 0, say_refusal: bool = True) -> Reply:
        """Mission mode from item `first_item` (a mode change: with no mission it is refused in flight, accepted
        on the ground as PX4 accepts any mode while disarmed)."""
        if not 0 <= first_item < max(1, len(self.mission)):
            return self._refuse(CommandResult.DENIED, f"Mission denied: no item {first_item}")
        self.mission_task = None
        self._mission_start = first_item
        return self.set_mode(FlightMode.AUTO_MISSION, say_refusal)

    # -- internals -----------------------------------------------------------------------------
    def _switch(self, mode: FlightMode, why: str, task: nav.Task | None = None) -> None:
        """The one place the mode changes: into `mode` with its task (`task`, else the mode's own), said when the
        mode is another."""
        est = self._est
        previous = self.mode
        self.mode = mode
        if est is not None and self.armed:
            self.task = task if task is not None else self._task_for(mode, est)
        if mode is not previous:
            self._event(Severity.INFO, f"Mode {mode.label} ({why})", internal=True)

    def _task_for(self, mode: FlightMode, est: Estimate) -> nav.Task | None:
        t, p = self.time_s, self.params
        home = self.home or est.position_ned_m
        yaw = yaw_from_quat(est.quaternion)
        if mode is FlightMode.AUTO_TAKEOFF:
            return nav.takeoff_task(est, t, p, home[2], self._takeoff_alt)
        if mode is FlightMode.AUTO_LAND:
            sp = nav.stop_point(est, p["MPC_ACC_HOR"])
            return nav.LandTask((sp[0], sp[1]), yaw, home[2], p)
        if mode is FlightMode.AUTO_RTL:
            dest, return_z = nav.rtl_return(est.position_ned_m, p, home, self.rally_points)
            origin_alt = self.origin_alt_m()
            above = math.ceil(dest[2] - return_z)
            at = f"{math.ceil(origin_alt - return_z)} m" if origin_alt is not None else f"{above} m"
            self._event(Severity.INFO, f"RTL: start return at {at} ({above} m above destination)")
            return nav.rtl_task(est, t, p, home, self.rally_points)
        if mode is FlightMode.AUTO_MISSION:
            if self.mission_task is None or self.mission_task.progress.finished:
                self.mission_task = nav.MissionTask(self.mission, p, home, self._mission_start, self.rally_points)
                self.mission_task.cruise = self.cruise_speed_m_s
                self._mission_start = 0
            return self.mission_task
        if mode is FlightMode.OFFBOARD:
            return None
        if mode is FlightMode.POSCTL:
            return nav.ManualPositionTask(est, p, lambda: self.sticks if self.sticks_fresh() else None)
        return nav.HoldTask(nav.stop_point(est, p["MPC_ACC_HOR"]), yaw)

    def disarm_now(self, text: str) -> None:
        """Motors off at once, saying `text` (a failsafe's, the failure detector's)."""
        self._disarm(text)

    def _disarm_by(self, reason: ArmDisarmReason) -> None:
        self._disarm(f"Disarmed by {reason.text}", Px4Event("commander_disarmed_by", (reason,)))

    def _disarm(self, text: str, px4: Px4Event | None = None) -> None:
        """Motors off; the mode returns to the last intended mode that allows arming (UserModeIntention::
        onDisarm: after a Land-mode landing, Hold; after an offboard-loss landing, Offboard)."""
        self.armed = False
        self.failsafe = None
        self.task = None
        self._event(Severity.INFO, text, px4=px4)
        self.intended = self._after_disarm
        self._switch(self._after_disarm, "disarmed")

    def _refuse(self, result: CommandResult, reason: str) -> Reply:
        self._event(Severity.CRITICAL, reason)
        return Reply(result, reason, reported=True)

    def report(self, severity: Severity, text: str, internal: bool = False, px4: Px4Event | None = None) -> None:
        """Add an event from outside the commander (estimator, failsafes)."""
        self._event(severity, text, internal, px4)

    def _event(self, severity: Severity, text: str, internal: bool = False, px4: Px4Event | None = None) -> None:
        self.events.append(Event(self.time_us, severity, text, internal, px4))
