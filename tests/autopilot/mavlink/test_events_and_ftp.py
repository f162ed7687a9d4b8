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
from tests.autopilot.test_endpoint import Client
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
    [event] = of_type(client.run(5) + client.inbox, "EVENT")[:1]
    assert event.id == event_id("commander_armed_by") == EVENTS["commander_armed_by"].id
    assert event.id >> 24 == 1 and event.sequence == 65525  # the autopilot component; PX4's first sequence
    assert event.log_levels == 0x66 and event.arguments[0] == 4  # Info, internal and external; command_external
    assert event.destination_component == 0 and event.destination_system == 0
    assert "Armed by external command\t" in texts(client)  # the text too, ended with PX4's tab
    later = of_type(client.run(800), "CURRENT_EVENT_SEQUENCE")  # every 3 s
    assert later and later[-1].sequence == 65525 and later[-1].flags == 0


def test_a_missed_event_is_sent_again_and_one_gone_from_the_buffer_is_refused(client: Client) -> None:
    for _ in range(12):  # 24 events, past the buffer's 20, and past the sequence's wrap at 65535
        command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        command(client, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    sequences = [e.sequence for e in of_type(client.inbox, "EVENT")]
    assert sequences == [(65525 + i) & 0xFFFF for i in range(24)]  # wraps to 0 after 65535
    client.send(dialect.REQUEST_EVENT(1, 1, 11, 12))  # the last two
    again = client.run(2)
    assert [e.sequence for e in of_type(again, "EVENT")] == [11, 12]
    client.send(dialect.REQUEST_EVENT(1, 1, 65526, 65526))  # overwritten by later events
    [refusal] = of_type(client.run(2), "RESPONSE_EVENT_ERROR")
    assert refusal.sequence == 65526 and refusal.reason == dialect.MAV_EVENT_ERROR_REASON_UNAVAILABLE
    assert refusal.sequence_oldest_available == (65525 + 4) & 0xFFFF  # the oldest of the 20 kept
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
    rendered = [render(e) for e in of_type(client.inbox, "EVENT")]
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
