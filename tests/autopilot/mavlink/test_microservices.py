"""The parameter, mission and connect microservices a ground station uses, frame by frame.

Expected answers: https://mavlink.io/en/services/parameter.html (PARAM_VALUE after every
PARAM_SET, by index or name, PX4's bytewise integers: MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE),
https://mavlink.io/en/services/mission.html (requests in order, out-of-order requests repeated,
cancel by MISSION_ACK, timeouts, the MAV_MISSION_* errors, all three mission types) and PX4's
src/modules/mavlink/mavlink_receiver.cpp (AUTOPILOT_VERSION, PROTOCOL_VERSION on request; what it
does not stream is DENIED quietly).
"""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.params import PARAMS
from mavfleet.logs.mavlink_frames import split_frames
from tests.autopilot.test_endpoint import Client, upload

LAT, LON = 473977420, 85455940
WP = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), LAT + 100, LON, 5.0)


@pytest.fixture
def client() -> Client:
    return Client().ready()


def values(client: Client, ticks: int = 30) -> list:
    return [m for m in client.run(ticks) if m.get_type() == "PARAM_VALUE"]


# -- parameters -------------------------------------------------------------------------------------
def test_the_list_comes_whole_with_every_index_once(client: Client) -> None:
    client.send(client.enc.param_request_list_encode(1, 1))
    got = values(client, ticks=200)
    assert sorted(m.param_index for m in got) == list(range(len(PARAMS)))
    assert {m.param_count for m in got} == {len(PARAMS)}


def test_read_by_name_and_by_index_agree(client: Client) -> None:
    client.send(client.enc.param_request_read_encode(1, 1, b"MPC_XY_VEL_MAX", -1))
    by_name = values(client)[0]
    client.send(client.enc.param_request_read_encode(1, 1, b"", by_name.param_index))
    by_index = values(client)[0]
    assert by_name.param_id == by_index.param_id == "MPC_XY_VEL_MAX"
    assert by_name.param_value == by_index.param_value


def test_an_integer_travels_bytewise_and_every_set_is_answered(client: Client) -> None:
    ints = [d for d in PARAMS if d.is_int]
    assert ints, "no integer parameter to test with"
    d = ints[0]
    new = int(d.default) + 1 if d.max is None or d.default + 1 <= d.max else int(d.default) - 1
    wire = struct.unpack("<f", struct.pack("<i", new))[0]
    client.send(client.enc.param_set_encode(1, 1, d.name.encode(), wire, M.MAV_PARAM_TYPE_INT32))
    (answer,) = [m for m in values(client) if m.param_id == d.name]
    assert answer.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", answer.param_value))[0] == new


def test_a_refused_set_echoes_the_unchanged_value(client: Client) -> None:
    client.send(client.enc.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", -5.0, M.MAV_PARAM_TYPE_REAL32))
    (answer,) = [m for m in values(client) if m.param_id == "MPC_XY_VEL_MAX"]
    assert answer.param_value == pytest.approx(12.0)
    assert client.ep.stats.refused == 1


# -- missions -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mission_type", [M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                                          M.MAV_MISSION_TYPE_RALLY])  # fmt: skip
def test_each_mission_type_uploads_downloads_and_clears(client: Client, mission_type: int) -> None:
    item = {
        M.MAV_MISSION_TYPE_MISSION: WP,
        M.MAV_MISSION_TYPE_FENCE: (M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (80, 0, 0, 0), LAT,
                                   LON, 0.0),
        M.MAV_MISSION_TYPE_RALLY: (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT, (0, 0, 0, 0),
                                   LAT + 50, LON, 10.0),
    }[mission_type]  # fmt: skip
    assert upload(client, [item, item], mission_type).type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_request_list_encode(1, 1, mission_type))
    assert client.expect("MISSION_COUNT").count == 2
    client.send(client.enc.mission_request_int_encode(1, 1, 1, mission_type))
    got = client.expect("MISSION_ITEM_INT")
    assert (got.seq, got.command, got.x, got.mission_type) == (1, item[1], item[3], mission_type)
    client.send(client.enc.mission_request_int_encode(1, 1, 5, mission_type))
    assert client.expect("MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    client.send(client.enc.mission_clear_all_encode(1, 1, mission_type))
    assert client.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_request_list_encode(1, 1, mission_type))
    assert client.expect("MISSION_COUNT").count == 0


def test_an_out_of_order_item_is_not_taken_and_the_right_one_is_asked_again(client: Client) -> None:
    client.send(client.enc.mission_count_encode(1, 1, 2, 0))
    assert client.expect("MISSION_REQUEST").seq == 0  # PX4's link starts in float mode
    client.send(client.enc.mission_item_int_encode(1, 1, 1, WP[0], WP[1], 0, 1, *WP[2], WP[3], WP[4], WP[5], 0))
    assert client.expect("MISSION_REQUEST_INT").seq == 0  # still item 0, asked in the int form the client used


def test_the_first_request_is_legacy_and_an_unsupported_answer_switches_to_int_as_px4_with_mavsdk(
    client: Client,
) -> None:
    """PX4 asks for item 0 with MISSION_REQUEST; MAVSDK answers MISSION_ACK UNSUPPORTED, and PX4 asks for it
    again with MISSION_REQUEST_INT (mavlink_mission.cpp handle_mission_ack); the link stays in int mode."""
    client.send(client.enc.mission_count_encode(1, 1, 1, 0))
    assert client.expect("MISSION_REQUEST").seq == 0
    client.send(client.enc.mission_ack_encode(1, 1, M.MAV_MISSION_UNSUPPORTED, 0))
    assert client.expect("MISSION_REQUEST_INT").seq == 0
    client.send(client.enc.mission_item_int_encode(1, 1, 0, WP[0], WP[1], 0, 1, *WP[2], WP[3], WP[4], WP[5], 0))
    assert client.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_count_encode(1, 1, 1, 0))
    assert client.expect("MISSION_REQUEST_INT").seq == 0  # the next upload starts in int mode


def test_a_float_mission_item_upload_is_taken_and_downloads_answer_in_the_form_asked(client: Client) -> None:
    """MISSION_ITEM (degrees in floats) as PX4 takes it: the link goes to float mode; a legacy MISSION_REQUEST
    downloads a MISSION_ITEM, a MISSION_REQUEST_INT a MISSION_ITEM_INT of the same place."""
    frame = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
    client.send(client.enc.mission_count_encode(1, 1, 2, 0))
    for seq in range(2):
        assert client.expect("MISSION_REQUEST").seq == seq
        client.send(client.enc.mission_item_encode(1, 1, seq, frame, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                                                   47.3977420 + seq * 1e-5, 8.5455940, 5.0, 0))  # fmt: skip
    assert client.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    sent = [struct.unpack("<f", struct.pack("<f", 47.3977420 + seq * 1e-5))[0] for seq in range(2)]  # float32
    north = [item.position_ned_m[0] for item in client.vehicle.autopilot.commander.mission]
    assert north[1] - north[0] == pytest.approx((sent[1] - sent[0]) * 111_200, rel=0.01)  # m per degree
    client.send(client.enc.mission_request_encode(1, 1, 1, 0))
    got = client.expect("MISSION_ITEM")
    assert (got.seq, got.frame) == (1, frame) and got.x == pytest.approx(sent[1], abs=1e-6)
    client.send(client.enc.mission_request_int_encode(1, 1, 1, 0))
    assert client.expect("MISSION_ITEM_INT").x == round(sent[1] * 1e7)


def test_a_cancelled_upload_ends_quietly_and_keeps_the_old_plan(client: Client) -> None:
    assert upload(client, [WP]).type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_count_encode(1, 1, 3, 0))
    assert client.expect("MISSION_REQUEST_INT").seq == 0  # int mode since the first upload
    client.send(client.enc.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0))
    later = client.run(250 * 4)  # past every retry
    assert not [m for m in later if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")]
    assert len(client.vehicle.autopilot.commander.mission) == 1


def test_a_client_answering_with_wrong_items_is_asked_a_bounded_number_of_times_then_refused(client: Client) -> None:
    client.send(client.enc.mission_count_encode(1, 1, 2, 0))
    requests, acks = 0, []
    for _ in range(250 * 2):
        for m in client.run():
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                requests += 1
                client.send(client.enc.mission_item_int_encode(1, 1, 1, WP[0], WP[1], 0, 1, *WP[2], WP[3], WP[4], WP[5],
                                                               0))  # fmt: skip
            elif m.get_type() == "MISSION_ACK":
                acks.append(m.type)
    assert requests == 6 and acks == [M.MAV_MISSION_INVALID_SEQUENCE]  # the first and five more, then no more


def test_a_stalled_upload_is_asked_again_then_given_up_with_operation_cancelled(client: Client) -> None:
    client.send(client.enc.mission_count_encode(1, 1, 2, 0))
    msgs = client.run(250 * 5)
    requests = [m for m in msgs if m.get_type() == "MISSION_REQUEST"]  # no item came: the link stays in float mode
    acks = [m for m in msgs if m.get_type() == "MISSION_ACK"]
    assert len(requests) == 6  # the first and five retries, 0.5 s apart
    assert acks and acks[0].type == M.MAV_MISSION_OPERATION_CANCELLED


@pytest.mark.parametrize(("count", "error"), [(501, M.MAV_MISSION_NO_SPACE)])
def test_too_many_items_is_no_space(client: Client, count: int, error: int) -> None:
    client.send(client.enc.mission_count_encode(1, 1, count, 0))
    assert client.expect("MISSION_ACK").type == error


# -- what a ground station asks on connect ------------------------------------------------------------
def test_autopilot_version_and_protocol_version_on_request(client: Client) -> None:
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    version = client.expect("AUTOPILOT_VERSION")
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_FTP):  # fmt: skip
        assert version.capabilities & cap
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0))
    raw = []
    for _ in range(10):  # PROTOCOL_VERSION (300) is not in pymavlink's common dialect: look at the frames
        client.vehicle.tick()
        client.ep.update(client.vehicle.sim.time_us)
        raw += client.peer.receive()
    frames = [f for data in raw for f in split_frames(data)]
    proto = [f for f in frames if f.msgid == 300]
    assert proto, "no PROTOCOL_VERSION"
    version, min_version, max_version = struct.unpack_from("<HHH", proto[0].data, 10)
    assert version >= 200 and max_version >= 200
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 395, 0, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_DENIED  # COMPONENT_INFORMATION: COMPONENT_METADATA's
