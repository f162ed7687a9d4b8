"""PX4's events protocol and MAVLink FTP on the endpoint, over in-memory links with a real vehicle behind it:
what a ground station needs to show the vehicle's events (PX4's mavlink_events.cpp, mavlink_ftp.cpp)."""

from __future__ import annotations

import json
import re
import struct
import zlib

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink import dialect
from mavfleet.autopilot.mavlink.events_metadata import EVENTS, event_id
from mavfleet.autopilot.mavlink.ftp import HEADER, MAX_DATA, FtpError, Opcode
from tests.autopilot.mavlink.test_microservices import WP
from tests.autopilot.test_endpoint import Client, upload
from tests.conformance.px4 import texts


@pytest.fixture
def client() -> Client:
    return Client().ready()


def command(c: Client, cmd: int, *params: float) -> int:
    p = [*params, *[0.0] * (7 - len(params))]
    c.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    return c.expect("COMMAND_ACK").result


def of_type(msgs: list, kind: str) -> list:
    return [m for m in msgs if m.get_type() == kind]


def ftp(c: Client, opcode: int, data: bytes = b"", offset: int = 0, session: int = 0, seq: int = 7, ticks: int = 2):
    """Send one FTP request; the replies to it, as (header fields, data)."""
    header = HEADER.pack(seq, session, opcode, len(data), 0, 0, 0, offset)
    c.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list((header + data).ljust(251, b"\0"))))
    out = []
    for m in of_type(c.run(ticks), "FILE_TRANSFER_PROTOCOL"):
        raw = bytes(m.payload)
        fields = HEADER.unpack_from(raw)
        out.append((fields, raw[HEADER.size : HEADER.size + fields[3]]))
    return out


def download(c: Client, path: str) -> bytes:
    """What a client reads: the general metadata's way, open, read to the end, terminate."""
    [((_, _, opcode, _, _, _, _, _), size)] = ftp(c, Opcode.OPEN_FILE_RO, path.encode() + b"\0")
    assert opcode == Opcode.ACK, path
    total, content = struct.unpack("<I", size)[0], b""
    while len(content) < total:
        [(_, chunk)] = ftp(c, Opcode.READ_FILE, offset=len(content))
        content += chunk
    ftp(c, Opcode.TERMINATE_SESSION)
    return content


def test_arming_sends_pxs_event_with_its_reason_after_a_reset_sequence(client: Client) -> None:
    first = of_type(client.run(2), "CURRENT_EVENT_SEQUENCE")
    assert first and first[0].flags == dialect.MAV_EVENT_CURRENT_SEQUENCE_FLAGS_RESET  # no event yet
    assert command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    client.run(5)
    [event] = [e for e in of_type(client.inbox, "EVENT") if e.id == EVENTS["commander_armed_by"].id]
    assert event.id == event_id("commander_armed_by") == EVENTS["commander_armed_by"].id
    assert event.id >> 24 == 1 and event.id == 0x0190CAF3  # the autopilot component; PX4's id for the name
    assert event.log_levels == 0x66 and event.arguments[0] == 4  # Info, internal and external; command_external
    assert event.destination_component == 0 and event.destination_system == 0
    assert "Armed by external command\t" in texts(client)  # the text too, ended with PX4's tab
    later = of_type(client.run(1600), "CURRENT_EVENT_SEQUENCE")  # every 3 s (250 ticks a second)
    latest = of_type(client.inbox, "EVENT")[-1].sequence
    assert len(later) >= 2 and later[-1].sequence == latest and later[-1].flags == 0


def test_a_missed_event_is_sent_again_and_one_gone_from_the_buffer_is_refused(client: Client) -> None:
    for _ in range(12):  # 24 events, past the buffer's 20, and past the sequence's wrap at 65535
        command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    sequences = [e.sequence for e in of_type(client.inbox, "EVENT")]
    assert sequences[0] == 65525 and len(sequences) >= 24  # PX4's first sequence
    assert sequences == [(65525 + i) & 0xFFFF for i in range(len(sequences))]  # one after the other, 0 after 65535
    client.send(dialect.REQUEST_EVENT(1, 1, sequences[-2], sequences[-1]))  # the last two
    again = client.run(2)
    assert [e.sequence for e in of_type(again, "EVENT")] == sequences[-2:]
    client.send(dialect.REQUEST_EVENT(1, 1, 65526, 65526))  # overwritten by later events
    [refusal] = of_type(client.run(2), "RESPONSE_EVENT_ERROR")
    assert refusal.sequence == 65526 and refusal.reason == dialect.MAV_EVENT_ERROR_REASON_UNAVAILABLE
    assert refusal.sequence_oldest_available == sequences[-20]  # the oldest of the 20 kept
    assert (refusal.target_system, refusal.target_component) == (255, 190)


def test_the_component_metadata_leads_to_the_events_that_say_what_the_texts_say(client: Client) -> None:
    """COMPONENT_METADATA -> the general file over FTP -> the events file -> each EVENT's message: the same
    words as the STATUSTEXT that goes with it, as a ground station would render them."""
    client.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 397, 0, 0, 0, 0, 0, 0))
    [meta] = of_type(client.run(2), "COMPONENT_METADATA")
    assert meta.uri.startswith("mftp://")
    general_bytes = download(client, meta.uri[len("mftp:/") :])
    assert zlib.crc32(general_bytes) == meta.file_crc
    [events_entry] = json.loads(general_bytes)["metadataTypes"]
    assert events_entry["type"] == 4  # COMP_METADATA_TYPE_EVENTS
    events_bytes = download(client, events_entry["uri"][len("mftp:/") :])
    assert zlib.crc32(events_bytes) == events_entry["fileCrc"]
    component = json.loads(events_bytes)["components"]["1"]
    assert component["namespace"] == "px4"
    by_id = {int(sub): e for group in component["event_groups"].values() for sub, e in group["events"].items()}

    def render(event) -> str:  # libevents' "{1}": the first argument, an enum's entry by its description
        definition = by_id[event.id & 0xFFFFFF]
        kinds = [a["type"] for a in definition.get("arguments", [])]

        def arg(m: re.Match) -> str:
            enum = component["enums"][kinds[int(m[1]) - 1]]
            return enum["entries"][str(event.arguments[int(m[1]) - 1])]["description"]

        return re.sub(r"\{(\d+)\}", arg, definition["message"])

    command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    default = {int(sub) for sub in component["event_groups"]["default"]["events"]}  # what is shown as it comes
    rendered = [render(e) for e in of_type(client.inbox, "EVENT") if e.id & 0xFFFFFF in default]
    assert rendered == ["Armed by external command", "Disarmed by external command"]
    assert [t.rstrip("\t") for t in texts(client) if t.endswith("\t")] == rendered


def test_ftp_burst_lists_crc_and_refusals_as_px4(client: Client) -> None:
    general = "/etc/extras/component_general.json"
    [((_, _, op, _, _, _, _, _), size)] = ftp(client, Opcode.OPEN_FILE_RO, b"etc/./extras//component_general.json\0")
    assert op == Opcode.ACK  # the path as MAVSDK sends it from mftp://, normalised
    total = struct.unpack("<I", size)[0]
    [(fields, data)] = ftp(client, Opcode.OPEN_FILE_RO, general.encode() + b"\0")
    assert fields[2] == Opcode.NAK and data == bytes((FtpError.NO_SESSIONS_AVAILABLE,))  # one session, as PX4
    replies = ftp(client, Opcode.BURST_READ_FILE, seq=40)
    acks = [(f, d) for f, d in replies if f[2] == Opcode.ACK]
    assert b"".join(d for _, d in acks) == download_whole(total, acks)
    assert [f[0] for f, _ in replies] == list(range(41, 41 + len(replies)))  # the request's seq + 1, and on
    assert replies[-1][0][2] == Opcode.NAK and replies[-1][1] == bytes((FtpError.EOF,))  # a burst ends with EOF
    [(fields, data)] = ftp(client, Opcode.READ_FILE, offset=total)
    assert fields[2] == Opcode.NAK and data == bytes((FtpError.EOF,))
    [(fields, data)] = ftp(client, Opcode.CALC_FILE_CRC32, general.encode() + b"\0")
    assert struct.unpack("<I", data)[0] == zlib.crc32(b"".join(d for _, d in acks))
    ftp(client, Opcode.TERMINATE_SESSION)
    [(fields, data)] = ftp(client, Opcode.READ_FILE)
    assert fields[2] == Opcode.NAK and data == bytes((FtpError.INVALID_SESSION,))
    [(fields, data)] = ftp(client, Opcode.LIST_DIRECTORY, b"/etc/extras\0")
    assert data.split(b"\0")[:-1] == [b"Fall_events.json\t%d" % len(download(client, "/etc/extras/all_events.json")),
                                      b"Fcomponent_general.json\t%d" % total]  # fmt: skip
    [(fields, data)] = ftp(client, Opcode.LIST_DIRECTORY, b"/\0")
    assert data == b"Detc\0"
    [(fields, data)] = ftp(client, Opcode.LIST_DIRECTORY, b"/\0", offset=1)
    assert data == bytes((FtpError.EOF,))
    for opcode in (Opcode.CREATE_FILE, Opcode.REMOVE_FILE, Opcode.OPEN_FILE_WO):  # a read-only file system
        [(fields, data)] = ftp(client, opcode, general.encode() + b"\0")
        assert fields[2] == Opcode.NAK and data == bytes((FtpError.FAIL_ERRNO, 30))  # EROFS
    [(fields, data)] = ftp(client, Opcode.OPEN_FILE_RO, b"/etc/nothing\0")
    assert data == bytes((FtpError.FAIL_ERRNO, 2))  # ENOENT
    [(fields, data)] = ftp(client, 99)
    assert fields[4] == 99 and data == bytes((FtpError.UNKNOWN_COMMAND,))


def download_whole(total: int, acks: list) -> bytes:
    """The burst's packets follow each other from offset 0 to the file's end, each as long as a packet holds."""
    offset = 0
    for fields, data in acks:
        assert fields[7] == offset and (len(data) == MAX_DATA or offset + len(data) == total)
        offset += len(data)
    assert offset == total
    return b"".join(d for _, d in acks)


def test_a_malformed_ftp_request_is_refused_with_invalid_data_size(client: Client) -> None:
    header = HEADER.pack(3, 0, Opcode.OPEN_FILE_RO, 250, 0, 0, 0, 0)  # more data than a packet holds
    client.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(header.ljust(251, b"\0"))))
    [reply] = of_type(client.run(2), "FILE_TRANSFER_PROTOCOL")
    raw = bytes(reply.payload)
    assert HEADER.unpack_from(raw)[2] == Opcode.NAK and raw[HEADER.size] == FtpError.INVALID_DATA_SIZE


def test_the_messages_pymavlink_lacks_have_mavlinks_crc_extra_and_round_trip() -> None:
    """The CRC_EXTRA of each, computed from its fields, is the one MAVLink's C headers carry (a wrong one and
    every receiver drops the frame)."""
    d = dialect
    expected = {d.PROTOCOL_VERSION: 217, d.EVENT: 160, d.CURRENT_EVENT_SEQUENCE: 106, d.REQUEST_EVENT: 33,
                d.RESPONSE_EVENT_ERROR: 77, d.COMPONENT_METADATA: 182}  # fmt: skip
    assert {cls: cls.crc_extra for cls in expected} == expected
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    [back] = M.MAVLink(None).parse_buffer(dialect.COMPONENT_METADATA(5, 7, b"mftp://etc/x.json").pack(mav))
    assert (back.time_boot_ms, back.file_crc, back.uri) == (5, 7, "mftp://etc/x.json")


def report_after(client: Client, cmd: int = M.MAV_CMD_RUN_PREARM_CHECKS) -> list:
    """The health and arming-check report the command makes the vehicle send: its events, in order."""
    before = len(client.inbox)
    assert command(client, cmd) == M.MAV_RESULT_ACCEPTED
    client.run(2)
    names = {d.id: name for name, d in EVENTS.items()}
    events = [(names[e.id], bytes(e.arguments), e.log_levels) for e in of_type(client.inbox[before:], "EVENT")]
    start = max(i for i, e in enumerate(events) if e[0] == "commander_arming_check_summary")
    return events[start:]


def test_the_prearm_check_report_says_per_mode_what_blocks_arming_as_px4s_mode_checks(client: Client) -> None:
    """On the ground, a position, no mission, no setpoints, no sticks: PX4's Report::report order and bits."""
    events = report_after(client)
    names = [name for name, _, _ in events]
    assert names[0] == "commander_arming_check_summary" and names[-1] == "commander_health_summary"
    assert set(names[1:-1]) == {"check_modes_mission", "check_modes_offboard_signal", "check_modes_home_position",
                                "check_modes_manual_control"}  # fmt: skip
    _, error, warning, can_arm, can_run = struct.unpack_from("<BIIII", events[0][1])
    group = {"posctl": 1 << 2, "mission": 1 << 3, "loiter": 1 << 4, "rtl": 1 << 5, "offboard": 1 << 14,
             "takeoff": 1 << 17, "land": 1 << 18}  # fmt: skip
    # Return lacks a home, the rest a mission, setpoints or sticks; Land prevents arming only once selected, as
    # ModeChecks::checkArmingRequirement looks at the current mode
    assert can_arm == group["loiter"] | group["takeoff"] | group["land"]
    assert can_run & group["loiter"] and can_run & group["land"] and not can_run & group["mission"]
    assert error == 1 << 20 and warning == 1 << 7  # system (no offboard signal, an error); remote control (a warning)
    assert events[0][2] == 0x88  # Protocol: for the protocol, not shown
    checks = {name: struct.unpack_from("<IB", args) + (levels,) for name, args, levels in events[1:-1]}
    assert checks["check_modes_mission"] == (group["mission"], 20, 0x66)  # Info
    assert checks["check_modes_offboard_signal"] == (group["offboard"], 20, 0x33)  # Error
    assert checks["check_modes_manual_control"] == (0xFFFFFFFF, 7, 0x44)  # Warning, reported for every mode
    _, present, h_error, h_warning = struct.unpack_from("<BIII", events[-1][1])
    assert present & (1 << 3) and present & (1 << 28) and (h_error, h_warning) == (0, 0)  # GPS, accelerometer


def test_selecting_land_blocks_arming_in_it(client: Client) -> None:
    assert command(client, M.MAV_CMD_DO_SET_MODE, 1, 4, 6) == M.MAV_RESULT_ACCEPTED  # AUTO.LAND
    events = report_after(client)
    assert "check_modes_cannot_takeoff" in [n for n, _, _ in events]
    assert not struct.unpack_from("<BIIII", events[0][1])[3] & 1 << 18


def test_a_mission_upload_clears_its_check_in_the_next_report(client: Client) -> None:
    report_after(client)
    assert upload(client, [WP, WP], M.MAV_MISSION_TYPE_MISSION).type == M.MAV_MISSION_ACCEPTED
    client.run(800)  # the report follows a change within the minimum interval (2 s)
    latest = [n for n, _, _ in report_after(client)]
    assert "check_modes_mission" not in latest and "check_modes_offboard_signal" in latest
