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
from mavfleet.autopilot.events import ACCEPTED, CommandResult, Reply, Severity
from mavfleet.autopilot.mavlink import px4
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.mavlink.mission_store import MissionStore
from mavfleet.autopilot.mavlink.telemetry import TelemetryService
from mavfleet.autopilot.modes import FlightMode

M = mavlink
COMMAND_RETRY_WINDOW_S = 3.0
AUTOPILOT_VERSION = M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2 that forces the action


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
        if msg.get_type() == "COMMAND_INT":
            return cls(msg.command, p, msg.x / 1e7, msg.y / 1e7, msg.z, msg.frame, 0)
        return cls(msg.command, p, msg.param5, msg.param6, msg.param7, M.MAV_FRAME_GLOBAL, msg.confirmation)


def denied(reason: str) -> Reply:
    return Reply(CommandResult.DENIED, reason)


class CommandService:
    """COMMAND_LONG / COMMAND_INT: each command executed once, answered with COMMAND_ACK to its sender.

    A retry (confirmation > 0) of a command done in the last COMMAND_RETRY_WINDOW_S is answered
    with the first answer and not executed again. A refusal the commander did not report itself
    is said in STATUSTEXT.
    """

    def __init__(
        self, ctx: ServiceContext, commander: Commander, missions: MissionStore, telemetry: TelemetryService
    ) -> None:
        self.ctx = ctx
        self.commander = commander
        self.missions = missions
        self.telemetry = telemetry
        self._recent: dict[tuple[int, int, int], tuple[float, CommandResult]] = {}
        self.by_command = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_NAV_LAND: self.land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, link: self.commander.set_mode(FlightMode.AUTO_RTL),
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self.set_message_interval,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda c, link: self.send_once(link, AUTOPILOT_VERSION),
            M.MAV_CMD_REQUEST_PROTOCOL_VERSION: lambda c, link: self.send_once(link, px4.ProtocolVersionMessage.id),
            M.MAV_CMD_GET_HOME_POSITION: lambda c, link: self.send_once(link, M.MAVLINK_MSG_ID_HOME_POSITION),
        }  # fmt: skip

    def handlers(self) -> dict[str, Handler]:
        return {"COMMAND_LONG": self.handle, "COMMAND_INT": self.handle}

    def handle(self, link: Link, msg) -> None:
        cmd = Command.from_message(msg)
        key = (msg.get_srcSystem(), msg.get_srcComponent(), cmd.command)
        recent = self._recent.get(key)
        now = self.ctx.time_s
        if cmd.confirmation > 0 and recent is not None and now - recent[0] < COMMAND_RETRY_WINDOW_S:
            result = recent[1]  # a retry of one already done: answer, do not do it twice
        else:
            reply = self.execute(cmd, link)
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

    def execute(self, cmd: Command, link: Link) -> Reply:
        handler = self.by_command.get(cmd.command)
        if handler is None:
            return Reply(CommandResult.UNSUPPORTED, f"Command {cmd.command} not supported")
        if not all(math.isfinite(p) or math.isnan(p) for p in cmd.params):
            return denied(f"Command {cmd.command} denied: infinite parameter")
        return handler(cmd, link)

    # -- handlers -------------------------------------------------------------------------------
    def arm_disarm(self, cmd: Command, link: Link) -> Reply:
        arm, force = cmd.params[0], cmd.params[1] == FORCE_MAGIC
        if arm == 1.0:
            return self.commander.arm(force)
        if arm == 0.0:
            return self.commander.disarm(force)
        return denied(f"Arming denied: param1 must be 0 or 1, got {arm!r}")

    def takeoff(self, cmd: Command, link: Link) -> Reply:
        alt = cmd.alt_m
        if math.isnan(alt):
            return self.commander.takeoff()
        if not math.isfinite(alt):
            return denied("Takeoff denied: altitude not finite")
        relative = alt if _relative(cmd.frame) else alt - self.ctx.vehicle.home_alt_m()
        return self.commander.takeoff(relative)

    def land(self, cmd: Command, link: Link) -> Reply:
        return self.commander.set_mode(FlightMode.AUTO_LAND)

    def set_mode(self, cmd: Command, link: Link) -> Reply:
        base, main, sub = cmd.params[0], cmd.params[1], cmd.params[2]
        if math.isnan(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return denied("Mode change denied: only PX4 custom modes are supported")
        mode = px4.mode_from_custom(int(main) if math.isfinite(main) else 0, int(sub) if math.isfinite(sub) else 0)
        if mode is None:
            return denied(f"Mode change denied: PX4 mode {main:g}/{sub:g} not available (no RC on this vehicle)")
        if mode is FlightMode.AUTO_MISSION:
            return self.commander.start_mission(
                self.commander.mission_task.progress.current if self._resumable() else 0
            )
        return self.commander.set_mode(mode)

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
            down = frame.to_ned(cmd.lat_deg, cmd.lon_deg, cmd.alt_m)[2]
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
        first = cmd.params[0]
        index = self.missions.local_index(int(first)) if math.isfinite(first) and first > 0 else 0
        return self.commander.start_mission(index)

    def set_message_interval(self, cmd: Command, link: Link) -> Reply:
        msg_id, interval_us = cmd.params[0], cmd.params[1]
        if not math.isfinite(msg_id) or not self.telemetry.can_stream(int(msg_id)):
            return denied(f"Message {msg_id:g} cannot be streamed")
        if math.isnan(interval_us) or interval_us == 0:
            self.telemetry.set_interval(link, int(msg_id), None)
        elif interval_us == -1:
            self.telemetry.set_interval(link, int(msg_id), -1)
        elif 1000 <= interval_us <= 100_000_000:  # 1 kHz to once every 100 s
            self.telemetry.set_interval(link, int(msg_id), int(interval_us))
        else:
            return denied(f"Interval {interval_us:g} us out of range")
        return ACCEPTED

    def request_message(self, cmd: Command, link: Link) -> Reply:
        msg_id = cmd.params[0]
        if not math.isfinite(msg_id):
            return denied("Message request denied: no message id")
        return self.send_once(link, int(msg_id))

    def send_once(self, link: Link, msg_id: int) -> Reply:
        """One message now. A message this vehicle does not have (COMPONENT_INFORMATION 395 and
        COMPONENT_METADATA 397 among them: there is no MAVLink FTP to host metadata files) is DENIED
        quietly, as PX4's MavlinkReceiver::handle_request_message_command answers ground stations
        that ask on connect; one it has but cannot build yet (no position) is TEMPORARILY_REJECTED."""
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
