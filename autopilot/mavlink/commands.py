"""The MAVLink command protocol: COMMAND_LONG / COMMAND_INT to commander requests.

Each handler answers a Reply (MAV_RESULT and reason). NaN parameters mean "default", as the
command protocol says. Position parameters arrive as degrees (COMMAND_LONG) or degE7
integers (COMMAND_INT); altitudes are AMSL unless the frame says relative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.commander import Commander
from mavfleet.autopilot.events import ACCEPTED, ArmDisarmReason, CommandResult, Reply, Severity
from mavfleet.autopilot.mavlink import dialect, px4
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.events_service import EventsService
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.mavlink.mission_store import MissionStore
from mavfleet.autopilot.mavlink.telemetry import TelemetryService
from mavfleet.autopilot.modes import FlightMode

M = mavlink
COMMAND_RETRY_WINDOW_S = 3.0
AUTOPILOT_VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that forces the action
MISSION_PLANNER = 190  # MAV_COMP_ID_MISSIONPLANNER: a ground station, whose refused DO_SET_MODE PX4 explains


@dataclass(frozen=True, slots=True)
class Command:
    """One command, whichever message carried it."""

    command: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    frame: int  # MAV_FRAME of the position (COMMAND_LONG: global, AMSL)
    confirmation: int

    @classmethod
    def from_message(cls, msg) -> Command:
        p = (msg.param1, msg.param2, msg.param3, msg.param4)
        if msg.get_type() == "COMMAND_INT":  # INT32_MAX in x or y means "unchanged" (MAV_CMD_DO_REPOSITION)
            lat = math.nan if msg.x == INT32_MAX else msg.x / 1e7
            lon = math.nan if msg.y == INT32_MAX else msg.y / 1e7
            return cls(msg.command, p, lat, lon, msg.z, msg.frame, 0)
        return cls(msg.command, p, msg.param5, msg.param6, msg.param7, M.MAV_FRAME_GLOBAL, msg.confirmation)


INT32_MAX = 2**31 - 1


def denied(reason: str) -> Reply:
    return Reply(CommandResult.DENIED, reason)


class CommandService:
    """COMMAND_LONG / COMMAND_INT: each command executed once, answered with COMMAND_ACK to its sender.

    A retry (confirmation > 0) of a command done in the last COMMAND_RETRY_WINDOW_S is answered
    with the first answer and not executed again. A refusal the commander did not report itself
    is said in STATUSTEXT.
    """

    def __init__(
        self, ctx: ServiceContext, commander: Commander, missions: MissionStore, telemetry: TelemetryService,
        events: EventsService,
    ) -> None:  # fmt: skip
        self.ctx = ctx
        self.commander = commander
        self.missions = missions
        self.telemetry = telemetry
        self.events = events
        self._recent: dict[tuple[int, int, int], tuple[float, CommandResult]] = {}
        self.by_command = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch,
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda c, link: self.send_once(link, AUTOPILOT_VERSION),
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda c, link: self.send_once(link, dialect.PROTOCOL_VERSION.id),
            M.MAV_CMD_RUN_PREARM_CHECKS: self.run_prearm_checks,
            M.MAV_CMD_GET_HOME_POSITION: lambda c, link: self.send_once(link, M.MAVLINK_MSG_ID_HOME_POSITION),
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            M.MAV_CMD_DO_SET_HOME: self.set_home,
            M.MAV_CMD_PREFLIGHT_CALIBRATION: self.calibrate,
            M.MAV_CMD_DO_MOTOR_TEST: self.motor_test,
            M.MAV_CMD_INJECT_FAILURE: self.inject_failure,
            M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self.reboot,
        }  # fmt: skip

    def handlers(self) -> dict[str, Handler]:
        return {"COMMAND_LONG": self.handle, "COMMAND_INT": self.handle, "SET_MODE": self.handle_set_mode,
                "HEARTBEAT": self.heartbeat, "MANUAL_CONTROL": self.manual_control}  # fmt: skip

    def manual_control(self, link: Link, msg) -> None:
        """MANUAL_CONTROL (x, y, r in -1000..1000, z 0..1000) for this system, as PX4 maps it."""
        if msg.target not in (0, self.ctx.sysid):
            return
        self.commander.set_sticks(msg.x / 1000.0, msg.y / 1000.0, msg.z / 1000.0, msg.r / 1000.0)

    def heartbeat(self, link: Link, msg) -> None:
        if msg.type == M.MAV_TYPE_GCS:
            self.commander.gcs_heartbeat()

    def handle_set_mode(self, link: Link, msg) -> None:
        """The SET_MODE message, as PX4's receiver turns it into DO_SET_MODE (custom_mode: main in bits
        16-23, sub in 24-31) and its commander answers with that command's ACK."""
        main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        cmd = Command(M.MAV_CMD_DO_SET_MODE, (float(msg.base_mode), float(main), float(sub), 0.0), 0.0, 0.0, 0.0,
                      M.MAV_FRAME_GLOBAL, 0)  # fmt: skip
        reply = self.set_mode(cmd, link, msg.get_srcComponent())
        if not reply.ok:
            self.ctx.refused()
            if reply.reason and not reply.reported:
                self.ctx.statustext(Severity.WARNING, reply.reason)
        self.ctx.send(link, self.ctx.msg.command_ack_encode(
            M.MAV_CMD_DO_SET_MODE, int(reply.result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip

    def handle(self, link: Link, msg) -> None:
        cmd = Command.from_message(msg)
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd.command)
        recent = self._recent.get(key)
        now = self.ctx.time_s
        if cmd.confirmation > 0 and recent is not None and now - recent[0] < COMMAND_RETRY_WINDOW_S:
            result = recent[1]  # a retry of one already done: answer, do not do it twice
        else:
            reply = self.execute(cmd, link, msg.get_srcComponent())
            result = reply.result
            if not reply.ok and not reply.quiet:
                self.ctx.refused()
                if reply.reason and not reply.reported:
                    self.ctx.statustext(
                        Severity.CRITICAL if result is CommandResult.DENIED else Severity.WARNING, reply.reason
                    )
            self._recent[key] = (now, result)
        self.ctx.send(link, self.ctx.msg.command_ack_encode(
            cmd.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip

    def execute(self, cmd: Command, link: Link, source_component: int = MISSION_PLANNER) -> Reply:
        handler = self.by_command.get(cmd.command)
        if handler is None:
            return Reply(CommandResult.UNSUPPORTED, f"Command {cmd.command} not supported")
        if not all(math.isfinite(p) or math.isnan(p) for p in cmd.params):
            return denied(f"Command {cmd.command} denied: infinite parameter")
        if cmd.command == M.MAV_CMD_DO_SET_MODE:
            return self.set_mode(cmd, link, source_component)
        return handler(cmd, link)

    # -- handlers -------------------------------------------------------------------------------
    def arm_disarm(self, cmd: Command, link: Link) -> Reply:
        """As PX4's Commander::handle_command: the checks run for every arm that comes over MAVLink, forced or
        not; the magic param2 forces only a disarm in the air; a refusal is TEMPORARILY_REJECTED."""
        arm, force = cmd.params[0], cmd.params[1] == FORCE_MAGIC
        if arm == 1.0:
            return self.commander.arm()
        if arm == 0.0:
            return self.commander.disarm(force)
        return denied(f"Unsupported ARM_DISARM param: {arm:.3f}")

    def takeoff(self, cmd: Command, link: Link) -> Reply:
        alt = cmd.alt_m
        if math.isnan(alt):
            return self.commander.takeoff()
        if not math.isfinite(alt):
            return denied("Takeoff denied: altitude not finite")
        relative = alt if _relative(cmd.frame) else alt - self.ctx.vehicle.home_alt_m()
        return self.commander.takeoff(relative)

    def land(self, cmd: Command, link: Link) -> Reply:
        """Land mode, said as PX4's handle_command says it."""
        return self._said(self.commander.set_mode(FlightMode.AUTO_LAND), "Landing at current position")

    def return_to_launch(self, cmd: Command, link: Link) -> Reply:
        return self._said(self.commander.set_mode(FlightMode.AUTO_RTL), "Returning to launch")

    def _said(self, reply: Reply, text: str) -> Reply:
        if reply.ok:
            self.ctx.statustext(Severity.INFO, text)
        return reply

    def set_mode(self, cmd: Command, link: Link, source_component: int = MISSION_PLANNER) -> Reply:
        """DO_SET_MODE with PX4's custom modes; a refused switch is said only to a ground station (component
        190), as PX4's handle_command does."""
        base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if math.isnan(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return denied("Mode change denied: only PX4 custom modes are supported")
        mode = px4.mode_from_custom(int(main) if math.isfinite(main) else 0, int(sub) if math.isfinite(sub) else 0)
        if mode is None:
            return Reply(CommandResult.TEMPORARILY_REJECTED, f"Unsupported mode {main:g}/{sub:g}")
        say = source_component == MISSION_PLANNER
        if mode is FlightMode.AUTO_MISSION:
            first = self.commander.mission_task.progress.current if self._resumable() else 0
            return self.commander.start_mission(first, say_refusal=say)
        return self.commander.set_mode(mode, say_refusal=say)

    def reposition(self, cmd: Command, link: Link) -> Reply:
        frame = self.ctx.vehicle.frame()
        est = self.ctx.vehicle.estimate
        if frame is None or est is None:
            return Reply(CommandResult.TEMPORARILY_REJECTED, "Reposition denied: no position estimate")
        here = est.position_ned_m
        north, east, _ = (
            frame.to_ned(cmd.lat_deg, cmd.lon_deg, 0.0)
            if math.isfinite(cmd.lat_deg) and math.isfinite(cmd.lon_deg)
            else (here[0], here[1], 0.0)
        )
        if math.isnan(cmd.alt_m):
            down = here[2]
        elif _relative(cmd.frame):
            down = self.ctx.vehicle.home_local()[2] - cmd.alt_m
        else:
            down = frame.origin.alt_m - cmd.alt_m  # AMSL to the local frame's down
        if not all(math.isfinite(c) for c in (north, east, down)) or math.hypot(north, east) > 10_000.0:
            return denied("Reposition denied: target invalid or more than 10 km away")
        speed = cmd.params[0]
        return self.commander.reposition((north, east, down), speed if math.isfinite(speed) and speed > 0 else None)

    def change_speed(self, cmd: Command, link: Link) -> Reply:
        speed = cmd.params[1]
        if math.isnan(speed) or speed == -1.0:
            return ACCEPTED
        return self.commander.change_speed(speed)

    def mission_start(self, cmd: Command, link: Link) -> Reply:
        """As PX4's MISSION_START: DENIED without a valid mission; else Mission mode and arm, refused
        (TEMPORARILY_REJECTED) when either is."""
        first = cmd.params[0]
        if not self.commander.mission:
            return denied("Mission start denied! No valid mission")
        index = self.missions.local_index(int(first)) if math.isfinite(first) and first > 0 else 0
        reply = self.commander.start_mission(index)
        if reply.ok:
            reply = self.commander.arm(by=ArmDisarmReason.MISSION_START)
        return reply if reply.ok else Reply(CommandResult.TEMPORARILY_REJECTED, reply.reason, reported=True)

    def set_message_interval(self, cmd: Command, link: Link) -> Reply:
        msg_id, interval_us = cmd.params[0], cmd.params[1]
        if (
            not math.isfinite(msg_id)
            or not self.telemetry.can_stream(int(msg_id))
            or msg_id == M.MAVLINK_MSG_ID_HEARTBEAT
        ):
            # PX4's MavlinkReceiver::set_message_interval: no such stream (or HEARTBEAT), an error, said to no one
            return Reply(CommandResult.FAILED, f"Message {msg_id:g} cannot be streamed", quiet=True)
        if math.isnan(interval_us) or interval_us == 0:
            self.telemetry.set_interval(link, int(msg_id), None)
        elif interval_us == -1:
            self.telemetry.set_interval(link, int(msg_id), -1)
        elif 1000 <= interval_us <= 100_000_000:  # 1 kHz to once every 100 s
            self.telemetry.set_interval(link, int(msg_id), int(interval_us))
        else:
            return denied(f"Interval {interval_us:g} us out of range")
        return ACCEPTED

    def get_message_interval(self, cmd: Command, link: Link) -> Reply:
        """MESSAGE_INTERVAL for the id: the interval (us), -1 if not streamed, 0 if this vehicle has no such message."""
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id) or not 0 <= msg_id < 2**24:
            return denied(f"Message interval denied: message id {msg_id!r}")
        interval = self.telemetry.interval_us(link, int(msg_id))
        self.ctx.send(link, self.ctx.msg.message_interval_encode(int(msg_id), interval))
        return ACCEPTED

    def set_home(self, cmd: Command, link: Link) -> Reply:
        """param1 = 1: home here; else home at lat, lon, alt (param5-7, AMSL), within 10 km."""
        frame, est = self.ctx.vehicle.frame(), self.ctx.vehicle.estimate
        if frame is None or est is None or not est.position_valid:
            return Reply(CommandResult.TEMPORARILY_REJECTED, "Home denied: no position estimate")
        if cmd.params[0] == 1.0:
            return self.commander.set_home(est.position_ned_m)
        if not all(math.isfinite(c) for c in (cmd.lat_deg, cmd.lon_deg, cmd.alt_m)):
            return denied("Home denied: latitude, longitude and altitude must be given (or param1 = 1)")
        home = frame.to_ned(cmd.lat_deg, cmd.lon_deg, cmd.alt_m)
        if math.hypot(home[0], home[1]) > 10_000.0 or abs(home[2]) > 1000.0:
            return denied("Home denied: more than 10 km away or 1000 m from the origin's altitude")
        return self.commander.set_home(home)

    def calibrate(self, cmd: Command, link: Link) -> Reply:
        """Simulated sensors need no calibration: accepted while disarmed, and reported done as PX4 reports it."""
        if self.commander.armed:
            return denied("Calibration denied: armed")
        if not all(math.isfinite(p) for p in cmd.params):
            return denied("Calibration denied: parameters must be numbers")
        self.ctx.statustext(Severity.INFO, "[cal] calibration started: simulated sensors are calibrated")
        self.ctx.statustext(Severity.INFO, "[cal] calibration done")
        return ACCEPTED

    def motor_test(self, cmd: Command, link: Link) -> Reply:
        """param1 motor (1-based), param2 throttle type (0 percent, 1 PWM, 2 passthrough), param3 value,
        param4 timeout s: spins that motor while disarmed, as PX4's motor test."""
        motor, kind, value, timeout = cmd.params
        if self.commander.armed:
            return denied("Motor test denied: armed")
        n = self.ctx.vehicle.rotor_count
        if not (math.isfinite(motor) and 1 <= motor <= n and motor == int(motor)):
            return denied(f"Motor test denied: motor {motor!r} not in 1..{n}")
        if kind != M.MOTOR_TEST_THROTTLE_PERCENT or not (math.isfinite(value) and 0 <= value <= 100):
            return denied("Motor test denied: only a throttle percentage in 0..100 is supported")
        if not (math.isfinite(timeout) and 0 < timeout <= 30):
            return denied(f"Motor test denied: timeout {timeout!r} s not in (0, 30]")
        return self.commander.motor_test(int(motor) - 1, value / 100.0, timeout)

    def reboot(self, cmd: Command, link: Link) -> Reply:
        """param1: 0 nothing, 1 reboot the autopilot, 2 shutdown (a simulated vehicle has no power switch),
        3 reboot to bootloader (none here)."""
        action = cmd.params[0]
        if action == 0:
            return ACCEPTED
        if action == 1:
            return self.commander.request_reboot()
        return Reply(CommandResult.UNSUPPORTED, f"Reboot/shutdown action {action:g} not supported: only 1 (reboot)")

    def inject_failure(self, cmd: Command, link: Link) -> Reply:
        """param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance (0: all)."""
        unit, kind, instance = cmd.params[0], cmd.params[1], cmd.params[2]
        if not all(math.isfinite(x) and x == int(x) and x >= 0 for x in (unit, kind, instance)):
            return denied("Failure injection denied: unit, type and instance must be whole numbers >= 0")
        return self.commander.inject_failure(int(unit), int(kind), int(instance))

    def run_prearm_checks(self, cmd: Command, link: Link) -> Reply:
        """As PX4's Commander (VEHICLE_CMD_RUN_PREARM_CHECKS): the checks run and their report goes out now."""
        self.events.report_checks(force=True)
        return ACCEPTED

    def request_message(self, cmd: Command, link: Link) -> Reply:
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id):
            return denied("Message request denied: no message id")
        return self.send_once(link, int(msg_id))

    def send_once(self, link: Link, msg_id: int) -> Reply:
        """One message now. A message this vehicle does not have (COMPONENT_INFORMATION 395 among them, which
        COMPONENT_METADATA replaces) is DENIED quietly, as PX4's MavlinkReceiver::handle_request_message_command
        answers ground stations that ask on connect; one it has but cannot build yet (no position) is
        TEMPORARILY_REJECTED."""
        if not self.telemetry.send_once(link, msg_id):
            if self.telemetry.can_stream(msg_id):
                return Reply(CommandResult.TEMPORARILY_REJECTED, quiet=True)
            return Reply(CommandResult.DENIED, quiet=True)
        return ACCEPTED

    # -- helpers -----------------------------------------------------------------------------------
    def _resumable(self) -> bool:
        task = self.commander.mission_task
        return task is not None and not task.progress.finished


def _relative(frame: int) -> bool:
    return frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
