"""The MAVLink mission protocol for missions, fences and rally points.

Uploads are checked item by item and committed whole: a bad item ends the transfer with the
MISSION_ACK error that names the problem, and the vehicle keeps its previous plan. Mission
items become autopilot MissionItems in the local frame when the upload completes.

Each link keeps PX4's int mode (MavlinkMissionManager::_int_mode, src/modules/mavlink/mavlink_mission.cpp):
it starts in the legacy float mode, so an upload's first request is a MISSION_REQUEST; a MISSION_ITEM_INT or a
MISSION_REQUEST_INT from the client switches the link to the int messages, a MISSION_ITEM or a MISSION_REQUEST
back to the float ones, and a MISSION_ACK UNSUPPORTED during an upload (MAVSDK's answer to the legacy request)
switches it over and asks for the same item again. Downloads answer in the form asked for.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot import geofence
from mavfleet.autopilot.commander import Commander
from mavfleet.autopilot.geofence import FenceError
from mavfleet.autopilot.mathutil import NAN
from mavfleet.autopilot.mavlink.context import Handler, ServiceContext
from mavfleet.autopilot.mavlink.links import Link
from mavfleet.autopilot.mavlink.mission_store import MissionStore, RawItem
from mavfleet.autopilot.mavlink.telemetry import Builder
from mavfleet.autopilot.mission import ItemKind, MissionItem

M = mavlink
MAX_ITEMS = 500
RETRY_S = 0.5  # resend a MISSION_REQUEST(_INT) after this long without an answer (sim time)
MAX_RETRIES = 5  # requests again of one item (unanswered, or answered with another), as PX4's mavlink_mission.cpp
# PX4's MavlinkMissionManager::send (src/modules/mavlink/mavlink_mission.cpp) sends MISSION_ITEM_REACHED once when an
# item is reached, then "another 10 times" at its 1 Hz slow rate, so a client that lost one still hears it
REACHED_RESENDS = 10
REACHED_RESEND_PERIOD_S = 1.0

NAV_COMMANDS = {
    M.MAV_CMD_NAV_LOITER_UNLIM,
    M.MAV_CMD_NAV_WAYPOINT,
    M.MAV_CMD_NAV_TAKEOFF,
    M.MAV_CMD_NAV_LAND,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_LOITER_TIME,
}
MISSION_COMMANDS = NAV_COMMANDS | {M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_DO_JUMP}
FENCE_COMMANDS = {
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    M.MAV_CMD_NAV_FENCE_RETURN_POINT,
}
RALLY_COMMANDS = {M.MAV_CMD_NAV_RALLY_POINT}
INT_FRAMES = {M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
GLOBAL_FRAMES = {
    M.MAV_FRAME_GLOBAL,
    M.MAV_FRAME_GLOBAL_INT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
ALLOWED = {
    M.MAV_MISSION_TYPE_MISSION: MISSION_COMMANDS,
    M.MAV_MISSION_TYPE_FENCE: FENCE_COMMANDS,
    M.MAV_MISSION_TYPE_RALLY: RALLY_COMMANDS,
}


@dataclass
class Upload:
    link: Link
    sysid: int
    compid: int
    mission_type: int
    count: int
    items: list[RawItem]
    last_request_s: float
    retries: int = 0


class MissionService:
    """The mission protocol over the store of plans; uploaded missions go to the commander."""

    def __init__(self, ctx: ServiceContext, commander: Commander, store: MissionStore) -> None:
        self.ctx = ctx
        self.commander = commander
        self.store = store
        self._upload: Upload | None = None
        self._reached_sent = 0
        self._reached_resends = REACHED_RESENDS  # of the last reached item; none before the first
        self._reached_resend_at_s = 0.0
        self._last_current: tuple[int, int, int] | None = None
        self._int_links: set[Link] = set()  # the links in int mode; the others are in float mode

    def handlers(self) -> dict[str, Handler]:
        return {
            "MISSION_COUNT": self._start_upload,
            "MISSION_ITEM_INT": self._item,
            "MISSION_ITEM": self._item_float,
            "MISSION_REQUEST_LIST": self._send_count,
            "MISSION_REQUEST_INT": lambda link, msg: self._send_item(link, msg, int_mode=True),
            "MISSION_REQUEST": lambda link, msg: self._send_item(link, msg, int_mode=False),
            "MISSION_CLEAR_ALL": self._clear_all,
            "MISSION_SET_CURRENT": lambda link, msg: self._set_current(link, msg.seq),
            "MISSION_ACK": self._client_ack,
        }

    def _client_ack(self, link: Link, msg) -> None:
        """The end of a download (nothing to do), or during an upload, as PX4's handle_mission_ack: UNSUPPORTED
        switches the link's int mode and asks for the item again; OPERATION_CANCELLED ends the upload and the
        old plan stays (https://mavlink.io/en/services/mission.html, "Canceling Operations"); others change
        nothing."""
        up = self._upload
        if (up is None or up.link is not link or msg.mission_type != up.mission_type
                or (msg.get_srcSystem(), msg.get_srcComponent()) != (up.sysid, up.compid)):  # fmt: skip
            return
        if msg.type == M.MAV_MISSION_UNSUPPORTED:
            self._set_int_mode(link, link not in self._int_links)
            self._request(up)
        elif msg.type == M.MAV_MISSION_OPERATION_CANCELLED:
            self._upload = None

    def _set_int_mode(self, link: Link, int_mode: bool) -> None:
        if int_mode:
            self._int_links.add(link)
        else:
            self._int_links.discard(link)

    def builders(self) -> dict[int, Builder]:
        """Telemetry this service owns: MISSION_CURRENT (also sent on every change)."""
        return {
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda ctx: ctx.msg.mission_current_encode(*self.store.current_state())
        }

    # -- protocol ---------------------------------------------------------------------------------
    def _item_float(self, link: Link, msg) -> None:
        """A legacy MISSION_ITEM: the link goes to float mode and x, y are degrees, except in an int frame, whose
        x, y carry int32 degE7 in the floats' bits and which puts the link in int mode (PX4's
        parse_mavlink_mission_item reads them so)."""
        self._set_int_mode(link, msg.frame in INT_FRAMES)
        if msg.frame in INT_FRAMES:
            x, y = (struct.unpack("<i", struct.pack("<f", v))[0] for v in (msg.x, msg.y))
        else:
            x, y = (round(v * 1e7) if math.isfinite(v) else 0 for v in (msg.x, msg.y))
        self._take_item(link, msg, x, y)

    def _send_count(self, link: Link, msg) -> None:
        mission_type = msg.mission_type
        self.ctx.send(link, self.ctx.msg.mission_count_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), len(self.store.plan(mission_type)), mission_type))  # fmt: skip

    def _clear_all(self, link: Link, msg) -> None:
        mission_type = msg.mission_type
        types = list(ALLOWED) if mission_type == M.MAV_MISSION_TYPE_ALL else [mission_type]
        if mission_type != M.MAV_MISSION_TYPE_ALL and mission_type not in ALLOWED:
            self._ack(link, msg, mission_type, M.MAV_MISSION_UNSUPPORTED, "unknown mission type")
            return
        if M.MAV_MISSION_TYPE_MISSION in types and not self._commit_mission([]):
            self._ack(link, msg, mission_type, M.MAV_MISSION_DENIED, "Mission clear denied while flying it")
            return
        for each in types:
            self.store.plans[each] = []
        if M.MAV_MISSION_TYPE_RALLY in types:
            self.commander.rally_points = []
        if M.MAV_MISSION_TYPE_FENCE in types:
            self.commander.set_geofence(geofence.Geofence())
        self._ack(link, msg, mission_type, M.MAV_MISSION_ACCEPTED)

    def update(self) -> None:
        """Retries of a stalled upload, MISSION_ITEM_REACHED (and its re-sends) and MISSION_CURRENT on change."""
        up = self._upload
        if up is not None and self.ctx.time_s - up.last_request_s > RETRY_S:
            if up.retries >= MAX_RETRIES:
                self._upload = None
                self._ack(up.link, None, up.mission_type, M.MAV_MISSION_OPERATION_CANCELLED, "upload timed out",
                          target=(up.sysid, up.compid))  # fmt: skip
            else:
                up.retries += 1
                self._request(up)
        task = self.commander.mission_task
        if task is not None:
            reached = task.progress.reached
            while self._reached_sent < len(reached):
                seq = self.store.mavlink_seq(reached[self._reached_sent].index)
                self.ctx.broadcast(self.ctx.msg.mission_item_reached_encode(seq))
                self._reached_sent += 1
                self._reached_resends, self._reached_resend_at_s = 0, self.ctx.time_s + REACHED_RESEND_PERIOD_S
            if reached and self._reached_resends < REACHED_RESENDS and self.ctx.time_s >= self._reached_resend_at_s:
                seq = self.store.mavlink_seq(reached[-1].index)
                self.ctx.broadcast(self.ctx.msg.mission_item_reached_encode(seq))
                self._reached_resends += 1
                self._reached_resend_at_s = self.ctx.time_s + REACHED_RESEND_PERIOD_S
        state = self.store.current_state()
        if state != self._last_current:
            self._last_current = state
            self.ctx.broadcast(self.ctx.msg.mission_current_encode(*state))

    # -- upload -----------------------------------------------------------------------------------
    def _start_upload(self, link: Link, msg) -> None:
        mission_type = msg.mission_type
        if mission_type not in ALLOWED:
            self._ack(link, msg, mission_type, M.MAV_MISSION_UNSUPPORTED, f"unknown mission type {mission_type}")
            return
        if msg.count > MAX_ITEMS:
            self._ack(link, msg, mission_type, M.MAV_MISSION_NO_SPACE, f"{msg.count} items, at most {MAX_ITEMS}")
            return
        if msg.count == 0:
            if mission_type == M.MAV_MISSION_TYPE_MISSION and not self._commit_mission([]):
                self._ack(link, msg, mission_type, M.MAV_MISSION_DENIED, "Mission change denied while flying it")
                return
            self.store.plans[mission_type] = []
            if mission_type == M.MAV_MISSION_TYPE_FENCE:
                self.commander.set_geofence(geofence.Geofence())
            self._ack(link, msg, mission_type, M.MAV_MISSION_ACCEPTED)
            return
        self._upload = Upload(link, msg.get_srcSystem(), msg.get_srcComponent(), mission_type, msg.count, [], 0.0)
        self._request(self._upload)

    def _request(self, up: Upload) -> None:
        up.last_request_s = self.ctx.time_s
        encode = (
            self.ctx.msg.mission_request_int_encode
            if up.link in self._int_links
            else self.ctx.msg.mission_request_encode
        )
        self.ctx.send(up.link, encode(up.sysid, up.compid, len(up.items), up.mission_type))

    def _item(self, link: Link, msg) -> None:
        self._set_int_mode(link, True)
        self._take_item(link, msg, msg.x, msg.y)

    def _take_item(self, link: Link, msg, x: int, y: int) -> None:
        """The next item of the upload, MISSION_ITEM_INT or MISSION_ITEM, its position in degE7 (x, y)."""
        up = self._upload
        if up is None or msg.mission_type != up.mission_type:
            return  # a late duplicate, or nothing under way
        if msg.seq != len(up.items):  # out of order: ask again for the one we need, a bounded number of times
            up.retries += 1
            if up.retries > MAX_RETRIES:
                self._upload = None
                why = f"item {msg.seq} sent for item {len(up.items)}, {up.retries} times: upload cancelled"
                self._ack(link, msg, up.mission_type, M.MAV_MISSION_INVALID_SEQUENCE, why)
                return
            self._request(up)
            return
        item = RawItem(
            msg.frame,
            msg.command,
            msg.autocontinue,
            (msg.param1, msg.param2, msg.param3, msg.param4),
            x,
            y,
            msg.z,
        )
        error = self._check(item, up.mission_type)
        if error is not None:
            self._upload = None
            self._ack(link, msg, up.mission_type, error[0], f"item {msg.seq}: {error[1]}")
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up)
            return
        self._upload = None
        if up.mission_type == M.MAV_MISSION_TYPE_RALLY and not self._commit_rally(up.items):
            self._ack(link, msg, up.mission_type, M.MAV_MISSION_ERROR, "no position estimate yet: cannot place them")
            return
        if up.mission_type == M.MAV_MISSION_TYPE_FENCE:
            error = self._commit_fence(up.items)
            if error is not None:
                self._ack(link, msg, up.mission_type, error.code, f"Geofence rejected: {error}")
                return
        if up.mission_type == M.MAV_MISSION_TYPE_MISSION:
            converted = self._convert(up.items)
            if isinstance(converted, str):
                self._ack(link, msg, up.mission_type, M.MAV_MISSION_ERROR, converted)
                return
            if not self._commit_mission(converted, self._seq_map(up.items)):
                self._ack(link, msg, up.mission_type, M.MAV_MISSION_DENIED, "Mission change denied while flying it")
                return
        self.store.plans[up.mission_type] = up.items
        self._ack(link, msg, up.mission_type, M.MAV_MISSION_ACCEPTED)

    def _check(self, item: RawItem, mission_type: int) -> tuple[int, str] | None:
        if item.command not in ALLOWED[mission_type]:
            return M.MAV_MISSION_UNSUPPORTED, f"command {item.command} not supported"
        needs_position = item.command in NAV_COMMANDS - {M.MAV_CMD_NAV_RETURN_TO_LAUNCH} or mission_type != 0
        if needs_position and item.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} not supported (use a global frame)"
        if not all(math.isfinite(p) or math.isnan(p) for p in item.params):
            return M.MAV_MISSION_INVALID_PARAM1, "parameters must be finite or NaN"
        if needs_position:
            if not -90e7 <= item.x <= 90e7 or (item.x == 0 and item.command == M.MAV_CMD_NAV_WAYPOINT):
                return M.MAV_MISSION_INVALID_PARAM5_X, f"latitude {item.x / 1e7} invalid"
            if not -180e7 <= item.y <= 180e7:
                return M.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {item.y / 1e7} invalid"
            if not (math.isfinite(item.z) and -1000.0 <= item.z <= 10000.0):
                return M.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z} invalid"
        p1, p2 = item.params[0], item.params[1]
        if item.command == M.MAV_CMD_NAV_DELAY and not p1 >= 0:
            return M.MAV_MISSION_INVALID_PARAM1, f"delay {p1} s: only a delay in seconds (>= 0) is supported"
        if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) and p1 < 0:
            return M.MAV_MISSION_INVALID_PARAM1, f"hold time {p1} < 0"
        if item.command == M.MAV_CMD_NAV_WAYPOINT and p2 < 0:
            return M.MAV_MISSION_INVALID_PARAM2, f"acceptance radius {p2} < 0"
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and not (p2 == -1 or 0 < p2 <= 20):
            return M.MAV_MISSION_INVALID_PARAM2, f"speed {p2} m/s out of range"
        return None

    def _convert(self, items: list[RawItem]) -> list[MissionItem] | str:
        """Mission items in the local frame, or the reason they cannot be placed yet."""
        frame = self.ctx.vehicle.frame()
        if frame is None:
            return "no position estimate yet: cannot place the items"
        home_z = self.ctx.vehicle.home_local()[2]
        seq_map = self._seq_map(items)
        out = []
        for raw in items:
            p1, p2, _p3, p4 = raw.params
            if raw.command == M.MAV_CMD_DO_JUMP:
                target = int(p1) if math.isfinite(p1) and p1 == int(p1) else -1
                if target not in seq_map or not (math.isfinite(p2) and p2 >= 0):
                    return f"DO_JUMP to item {p1:g}, {p2:g} times: no such item, or a negative repeat"
                out.append(MissionItem(ItemKind.JUMP, jump_index=seq_map.index(target), repeat=int(p2)))
                continue
            if raw.command == M.MAV_CMD_DO_CHANGE_SPEED:
                if p2 > 0:
                    out.append(MissionItem(ItemKind.CHANGE_SPEED, speed_m_s=p2))
                continue
            if raw.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                out.append(MissionItem(ItemKind.RETURN_TO_LAUNCH))
                continue
            if raw.command == M.MAV_CMD_NAV_DELAY:
                out.append(MissionItem(ItemKind.DELAY, hold_s=max(0.0, p1) if math.isfinite(p1) else 0.0))
                continue
            north, east, down = frame.to_ned(raw.x / 1e7, raw.y / 1e7, 0.0)
            if raw.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                down = home_z - raw.z
            else:
                down = frame.to_ned(raw.x / 1e7, raw.y / 1e7, raw.z)[2]
            yaw = math.radians(p4) if math.isfinite(p4) else NAN
            if raw.command == M.MAV_CMD_NAV_LAND and raw.x == 0 and raw.y == 0:
                north = east = NAN  # land where it is
            kind = {
                M.MAV_CMD_NAV_LOITER_UNLIM: ItemKind.LOITER_UNLIM,
                M.MAV_CMD_NAV_WAYPOINT: ItemKind.WAYPOINT,
                M.MAV_CMD_NAV_LOITER_TIME: ItemKind.LOITER_TIME,
                M.MAV_CMD_NAV_TAKEOFF: ItemKind.TAKEOFF,
                M.MAV_CMD_NAV_LAND: ItemKind.LAND,
            }[raw.command]
            hold = max(0.0, p1) if kind in (ItemKind.WAYPOINT, ItemKind.LOITER_TIME) and math.isfinite(p1) else 0.0
            accept = p2 if kind is ItemKind.WAYPOINT and math.isfinite(p2) and p2 > 0 else NAN
            if kind is ItemKind.TAKEOFF:
                north = east = NAN
            out.append(MissionItem(kind, (north, east, down), hold, accept, yaw))
        return out

    @staticmethod
    def _seq_map(items: list[RawItem]) -> list[int]:
        """The uploaded seq of each autopilot item (a DO_CHANGE_SPEED without a speed makes none)."""
        return [
            i for i, raw in enumerate(items) if not (raw.command == M.MAV_CMD_DO_CHANGE_SPEED and raw.params[1] <= 0)
        ]

    def _commit_rally(self, items: list[RawItem]) -> bool:
        """Rally points for RTL, local NED (their altitude relative to home as the frame says)."""
        frame = self.ctx.vehicle.frame()
        if frame is None:
            return False
        home_z = self.ctx.vehicle.home_local()[2]
        points = []
        for raw in items:
            n, e, _ = frame.to_ned(raw.x / 1e7, raw.y / 1e7, raw.z)
            points.append((n, e, home_z))  # where RTL lands: the ground, taken level with home
        self.commander.rally_points = points
        return True

    def _commit_fence(self, items: list[RawItem]) -> FenceError | None:
        """Build and check the fence; the commander enforces it from now on. None when it is taken."""
        frame = self.ctx.vehicle.frame()
        if frame is None:
            return FenceError(M.MAV_MISSION_ERROR, "no position estimate yet: cannot place the fence")
        zones = [(raw.command, raw.params[0], frame.to_ned(raw.x / 1e7, raw.y / 1e7, 0.0)[:2]) for raw in items]
        est = self.ctx.vehicle.estimate
        home = self.commander.home or (est.position_ned_m if est is not None else None)
        try:
            fence = geofence.build(zones, (home[0], home[1]) if home is not None else None)
        except FenceError as exc:
            return exc
        self.commander.set_geofence(fence)
        return None

    def _commit_mission(self, items: list[MissionItem], seq_map: list[int] | None = None) -> bool:
        """Hand the mission to the commander; the store's seq map changes only if it takes it."""
        reply = self.commander.set_mission(items)
        if reply.ok:
            self._reached_sent, self._reached_resends = 0, REACHED_RESENDS
            self.store.seq_map = seq_map or []
        return reply.ok

    # -- download ---------------------------------------------------------------------------------
    def _send_item(self, link: Link, msg, int_mode: bool) -> None:
        """An item of a download, in the form asked for (MISSION_REQUEST_INT: MISSION_ITEM_INT; MISSION_REQUEST:
        MISSION_ITEM, x and y in degrees), which sets the link's int mode as PX4's handle_mission_request."""
        self._set_int_mode(link, int_mode)
        mission_type = msg.mission_type
        plan = self.store.plan(mission_type)
        if not 0 <= msg.seq < len(plan):
            self._ack(link, msg, mission_type, M.MAV_MISSION_INVALID_SEQUENCE, f"no item {msg.seq}")
            return
        raw = plan[msg.seq]
        current = 1 if msg.seq == self.store.current_state()[0] else 0
        encode, x, y = (self.ctx.msg.mission_item_int_encode, raw.x, raw.y) if int_mode else (
            self.ctx.msg.mission_item_encode, raw.x / 1e7, raw.y / 1e7)  # fmt: skip
        self.ctx.send(link, encode(msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, raw.frame, raw.command,
                                   current, raw.autocontinue, *raw.params, x, y, raw.z, mission_type))  # fmt: skip

    def _set_current(self, link: Link, seq: int) -> None:
        plan = self.store.plans[M.MAV_MISSION_TYPE_MISSION]
        if not 0 <= seq < len(plan):
            self.ctx.refuse(f"Mission item {seq} does not exist")
            return
        task = self.commander.mission_task
        if task is not None and not task.progress.finished:
            task.jump_to(self.store.local_index(seq))
        self._last_current = None

    def _ack(self, link: Link, msg, mission_type: int, result: int, why: str = "", target=None) -> None:
        if why:
            self.ctx.refuse(f"Mission: {why}")
        sysid, compid = target or (msg.get_srcSystem(), msg.get_srcComponent())
        self.ctx.send(link, self.ctx.msg.mission_ack_encode(sysid, compid, result, mission_type))
