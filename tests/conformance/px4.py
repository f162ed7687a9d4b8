"""A ground station's side of one vehicle, as a conformance test needs it: commands answered by their ACK,
texts, HEARTBEATs, and a hover to start from. A real vehicle (JSBSim + the autopilot) behind its MAVLink
endpoint on in-memory links (tests.autopilot.test_endpoint.Client)."""

from __future__ import annotations

import re
import struct

from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink.events_metadata import BASE_TYPES, ENUMS, EVENTS
from mavfleet.autopilot.modes import FlightMode
from tests.autopilot.test_endpoint import Client

PX4_CMD_RETRY = 50  # ticks to wait for an ACK (0.2 s)


def command(c: Client, cmd: int, *params: float, component: int = 190) -> int:
    """COMMAND_LONG from `component` (190: a ground station), its ACK's result."""
    p = list(params) + [0.0] * (7 - len(params))
    enc = M.MAVLink(None, srcSystem=255, srcComponent=component)
    c.peer.send(enc.command_long_encode(1, 1, cmd, 0, *p).pack(enc))
    for _ in range(PX4_CMD_RETRY):
        for m in c.run():
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m.result
    raise AssertionError(f"no ACK for {cmd}")


def set_mode(c: Client, mode: FlightMode, component: int = 190) -> int:
    return command(c, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.main_mode, mode.sub_mode,
                   component=component)  # fmt: skip


def arm(c: Client, force: bool = False) -> int:
    return command(c, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)


def texts(c: Client) -> list[str]:
    """Every STATUSTEXT so far, its chunks (same id, in chunk_seq order) joined, as a ground station shows them."""
    out: list[str] = []
    open_id = None
    for m in c.inbox:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id and m.id == open_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        open_id = m.id or None
    return out


def events(c: Client) -> list[str]:
    """Every EVENT so far as a ground station shows it: its message from the metadata, "{n}" the n-th argument (an
    enum's by its entry's description)."""
    by_id = {d.id: d for d in EVENTS.values()}
    out = []
    for m in c.inbox:
        if m.get_type() != "EVENT":
            continue
        definition, raw, values = by_id[m.id], bytes(m.arguments), []
        for kind, _ in definition.arguments:
            fmt = struct.Struct(BASE_TYPES[ENUMS[kind]["type"] if kind in ENUMS else kind])
            values.append(fmt.unpack_from(raw)[0])
            raw = raw[fmt.size :]

        def argument(match: re.Match, definition=definition, values=values) -> str:
            kind, value = definition.arguments[int(match[1]) - 1][0], values[int(match[1]) - 1]
            return ENUMS[kind]["entries"][str(value)]["description"] if kind in ENUMS else str(value)

        out.append(re.sub(r"\{(\d+)\}", argument, definition.message))
    return out


def heartbeat(c: Client):
    return c.expect("HEARTBEAT", ticks=300)


def mode_of(hb) -> FlightMode | None:
    return next((m for m in FlightMode if m.custom_mode == hb.custom_mode), None)


def hover(c: Client, alt: float = 2.5) -> None:
    """Armed and hovering alt m above home, in Hold, by MAVLink as a ground station does it."""
    ground_amsl = c.vehicle.truth.alt_m
    assert arm(c) == M.MAV_RESULT_ACCEPTED
    assert command(c, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                   ground_amsl + alt) == M.MAV_RESULT_ACCEPTED  # fmt: skip
    for _ in range(250 * 20):
        c.run()
        if c.vehicle.mode is FlightMode.AUTO_LOITER:
            break
    assert c.vehicle.mode is FlightMode.AUTO_LOITER, c.vehicle.mode
    c.run(250)
    assert abs(c.vehicle.truth_local()[2] + alt) < 0.3
