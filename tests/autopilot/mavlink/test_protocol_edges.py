"""Protocol edges a ground station relies on, frame by frame, against a real vehicle over in-memory links.

Expected answers from the MAVLink spec (https://mavlink.io/en/guide/serialization.html: the
sequence number; https://mavlink.io/en/services/command.html) and PX4's sources
(src/modules/mavlink/mavlink_receiver.cpp `handle_request_message_command`: a message it does not
stream is DENIED, with no text; src/modules/mavlink/streams/GPS_RAW_INT.hpp: eph/epv are HDOP/VDOP).
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink import MavlinkEndpoint, MemoryLink
from mavfleet.autopilot.mavlink.links import TCP_CLIENT_BUFFER_BYTES, TcpServerLink
from tests.autopilot.test_endpoint import Client, upload

LAT, LON = 473977420, 85455940


@pytest.fixture
def client() -> Client:
    return Client().ready()


def test_sequence_numbers_advance_on_each_link_and_wrap(client: Client) -> None:
    second, peer2 = MemoryLink.pair("second", "gcs2")
    client.ep.add_link(second)
    seqs1, seqs2 = [], []
    parser2 = M.MAVLink(None)
    for _ in range(2500):
        seqs1 += [m.get_seq() for m in client.run()]
        for data in peer2.receive():
            seqs2 += [m.get_seq() for m in parser2.parse_buffer(data) or []]
    for seqs in (seqs1, seqs2):
        assert len(seqs) > 300
        assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False)), seqs[:20]
        assert max(seqs) == 255 and min(seqs) == 0  # it wrapped


def test_gps_raw_int_carries_dops_and_the_accuracies_in_their_own_fields(client: Client) -> None:
    gps = client.expect("GPS_RAW_INT", ticks=300)
    sample = client.vehicle.autopilot.last_gps
    assert gps.eph == 80 and gps.epv == 120  # HDOP 0.8, VDOP 1.2 (x 100, unitless), not metres
    assert gps.h_acc == round(sample.eph_m * 1000) > 0  # mm
    assert gps.v_acc == round(sample.epv_m * 1000) > 0
    assert gps.vel_acc == round(sample.speed_accuracy_m_s * 1000) > 0


@pytest.mark.parametrize("msg_id", [395, 12345])  # COMPONENT_INFORMATION (COMPONENT_METADATA replaces it)
def test_a_request_for_a_message_it_does_not_have_is_denied_quietly(client: Client, msg_id: int) -> None:
    refused = client.ep.stats.refused
    client.inbox.clear()
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))
    ack = client.expect("COMMAND_ACK")
    assert ack.command == M.MAV_CMD_REQUEST_MESSAGE and ack.result == M.MAV_RESULT_DENIED
    client.run(20)
    texts = [m.text for m in client.inbox if m.get_type() == "STATUSTEXT"]
    assert not [t for t in texts if str(msg_id) in t or "not available" in t], texts
    assert client.ep.stats.refused == refused


def test_a_request_for_a_message_it_has_is_answered_with_the_message(client: Client) -> None:
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    ack = client.expect("COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in client.inbox)


def test_a_handler_bug_is_answered_failed_counted_and_reported(client: Client) -> None:
    client.ep.strict = False  # production behaviour

    def broken(link, msg):
        raise ZeroDivisionError("a bug")

    client.ep._routes["COMMAND_LONG"] = broken  # a handler with a bug in it
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    ack = client.expect("COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_FAILED and ack.target_system == 255 and ack.target_component == 190
    assert client.ep.stats.handler_errors == 1
    assert any("Internal error handling COMMAND_LONG" in m.text for m in client.inbox if m.get_type() == "STATUSTEXT")
    status = client.expect("SYS_STATUS", ticks=300)
    assert status.errors_count2 == 1


def test_in_strict_mode_a_handler_bug_fails_loudly() -> None:
    c = Client()
    c.ep.strict = True

    def broken(link, msg):
        raise ZeroDivisionError("a bug")

    c.ep._routes["COMMAND_LONG"] = broken
    c.send(c.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    with pytest.raises(ZeroDivisionError):
        c.run(2)


@pytest.mark.slow
def test_a_slow_tcp_client_gets_whole_frames_and_the_overflow_is_counted() -> None:
    server = TcpServerLink(("127.0.0.1", 0))
    port = server._server.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    deadline = time.monotonic() + 5
    while not server._clients and time.monotonic() < deadline:
        server.receive()
    server._clients[0].sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)  # a slow line: little in flight
    enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
    sent = 0
    frame = M.MAVLink_statustext_message(6, b"x" * 50, 0, 0)
    for _ in range(30_000):  # ~2 MB, far more than the socket and the queue hold while nobody reads
        data = frame.pack(enc)
        enc.seq = (enc.seq + 1) % 256
        server.send(data)
        sent += 1
    assert server.dropped_frames > 0
    assert server._clients[0].pending_bytes <= TCP_CLIENT_BUFFER_BYTES
    client.settimeout(0.5)
    got = bytearray()
    parser = M.MAVLink(None)
    msgs = []
    for _ in range(2000):
        server.receive()  # flushes what waited
        try:
            chunk = client.recv(65536)
        except TimeoutError:
            break
        if not chunk:
            break
        got.extend(chunk)
        msgs += parser.parse_buffer(bytes(chunk)) or []
    assert msgs and all(m.get_type() == "STATUSTEXT" for m in msgs), {m.get_type() for m in msgs}
    assert len(msgs) + server.dropped_frames == sent  # every frame either whole or counted as dropped
    client.close()
    server.close()


def test_a_second_tcp_client_is_accepted_while_the_first_stays_and_both_get_every_frame() -> None:
    server = TcpServerLink(("127.0.0.1", 0))
    port = server._server.getsockname()[1]
    clients = []
    for _ in range(2):  # the second connects while the first is being served
        clients.append(socket.create_connection(("127.0.0.1", port)))
        deadline = time.monotonic() + 2.0
        while len(server._clients) < len(clients) and time.monotonic() < deadline:
            server.receive()
            time.sleep(0.001)
    assert len(server._clients) == 2
    enc = M.MAVLink(None, srcSystem=1, srcComponent=1)
    for i in range(5):
        server.send(M.MAVLink_heartbeat_message(2, 12, 0, i, 4, 3).pack(enc))
    for client in clients:
        client.settimeout(1.0)
        got = b""
        while len(got) < 5 * 21:  # five heartbeats of 21 bytes each
            got += client.recv(65536)
        assert [m.custom_mode for m in M.MAVLink(None).parse_buffer(got)] == [0, 1, 2, 3, 4]
        client.close()
    server.close()


def _mission(with_speed_item: bool) -> list:
    wp = M.MAV_CMD_NAV_WAYPOINT
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [(rel, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0), LAT, LON, 5.0)]
    if with_speed_item:  # a DO_CHANGE_SPEED without a speed makes no autopilot item: the seq map shifts
        items.append((rel, M.MAV_CMD_DO_CHANGE_SPEED, (1, -1, -1, 0), 0, 0, 0.0))
    items += [(rel, wp, (0, 0, 0, 0), LAT + 9000, LON, 5.0), (rel, wp, (0, 0, 0, 0), LAT + 9000, LON + 9000, 5.0)]
    return items


def test_a_mission_upload_refused_in_flight_leaves_the_flown_missions_numbering(client: Client) -> None:
    assert upload(client, _mission(False)).type == M.MAV_MISSION_ACCEPTED
    client.vehicle.arm()
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    client.run(250 * 12)  # past take-off, towards seq 1
    before = [m.seq for m in client.inbox if m.get_type() == "MISSION_CURRENT"][-1]
    assert before >= 1
    ack = upload(client, _mission(True))
    assert ack.type != M.MAV_MISSION_ACCEPTED  # refused while flying it
    client.inbox.clear()
    client.run(250 * 3)
    current = [m.seq for m in client.inbox if m.get_type() == "MISSION_CURRENT"]
    assert current and all(s in (1, 2) for s in current), current  # the flown plan's numbers, not the refused one's
    assert current[0] == before


def test_an_endpoint_is_strict_only_when_built_so() -> None:
    c = Client()
    assert c.ep.strict  # the tests' client asks for it
    assert not MavlinkEndpoint(c.vehicle.autopilot, 2, [], truth=c.vehicle.sim.truth).strict  # production's default


def test_asking_again_for_the_same_interval_keeps_the_streams_phase(client: Client) -> None:
    def attitude_times(ticks: int) -> list[int]:
        return [m.time_boot_ms for m in client.run(ticks) if m.get_type() == "ATTITUDE"]

    before = attitude_times(100)[1:]  # (the first one catches up with the stream's phase)
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 66_667, 0, 0, 0, 0, 0))
    after = attitude_times(100)
    times = before + after
    # PX4's 15 Hz of a GCS link on 4 ms control ticks: 64 and 68 ms; a reset phase would put one in between
    assert set(b - a for a, b in zip(times, times[1:], strict=False)) <= {64, 68}
