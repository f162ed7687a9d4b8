"""The MAVLink endpoint over in-memory links (the same bytes as sockets), with a real vehicle behind it."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot import FlightMode
from mavfleet.autopilot.mathutil import yaw_from_quat
from mavfleet.autopilot.mavlink import MavlinkEndpoint, MemoryLink
from mavfleet.autopilot.setpoints import AttitudeSetpoint, RateSetpoint, TrajectorySetpoint
from mavfleet.sitl.vehicle import SimVehicle


class Client:
    """A GCS on the other end of an in-memory link."""

    def __init__(self, seed: int = 1) -> None:
        self.vehicle = SimVehicle("quad_x", seed=seed, trace=False)
        self.link, self.peer = MemoryLink.pair("vehicle", "client")
        self.ep = MavlinkEndpoint(
            self.vehicle.autopilot, 1, [self.link], truth=self.vehicle.sim.truth, strict_handlers=True
        )
        self.enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.inbox: list = []

    def send(self, msg) -> None:
        self.peer.send(msg.pack(self.enc))

    def run(self, ticks: int = 1) -> list:
        out = []
        for _ in range(ticks):
            self.vehicle.tick()
            self.ep.update(self.vehicle.sim.time_us)
            for data in self.peer.receive():
                out.extend(self.parser.parse_buffer(data) or [])
        self.inbox.extend(out)
        return out

    def expect(self, kind: str, ticks: int = 50):
        for _ in range(ticks):
            for msg in self.run():
                if msg.get_type() == kind:
                    return msg
        raise AssertionError(f"no {kind}")

    def ready(self) -> Client:
        self.vehicle.wait_ready()
        return self


@pytest.fixture
def client() -> Client:
    return Client().ready()


def test_command_retry_is_answered_not_executed_twice(client: Client) -> None:
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    client.vehicle.disarm()  # someone else disarms; a late retry of the arm must not re-arm
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, 0, 0, 0, 0, 0, 0))
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    assert not client.vehicle.armed


def test_takeoff_altitude_nan_uses_mis_takeoff_alt_and_amsl_otherwise(client: Client) -> None:
    client.vehicle.arm()
    home_alt = client.vehicle.truth.alt_m
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan,
                                               home_alt + 4.0))  # fmt: skip
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    client.run(250 * 8)
    assert client.vehicle.truth_local()[2] == pytest.approx(-4.0, abs=0.15)


def test_set_mode_to_a_mode_px4_does_not_have_is_temporarily_rejected(client: Client) -> None:
    client.send(client.enc.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0))  # main mode 9
    assert client.expect("COMMAND_ACK").result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert client.vehicle.mode is FlightMode.AUTO_LOITER


def upload(client: Client, items: list, mission_type: int = 0):
    client.send(client.enc.mission_count_encode(1, 1, len(items), mission_type))
    for _ in range(200):
        for msg in client.run():
            if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):  # PX4 asks for item 0 in the old form
                frame, cmd, params, x, y, z = items[msg.seq]
                client.send(
                    client.enc.mission_item_int_encode(1, 1, msg.seq, frame, cmd, 0, 1, *params, x, y, z, mission_type)
                )
            elif msg.get_type() == "MISSION_ACK":
                return msg
    raise AssertionError("no MISSION_ACK")


def test_fence_and_rally_upload_download_and_clear(client: Client) -> None:
    lat, lon = 473977420, 85455940
    fence = [(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (50, 0, 0, 0), lat, lon, 0.0)]
    rally = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_RALLY_POINT, (0, 0, 0, 0), lat + 100, lon, 10.0)]
    assert upload(client, fence, M.MAV_MISSION_TYPE_FENCE).type == M.MAV_MISSION_ACCEPTED
    assert upload(client, rally, M.MAV_MISSION_TYPE_RALLY).type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert client.expect("MISSION_COUNT").count == 1
    client.send(client.enc.mission_request_int_encode(1, 1, 0, M.MAV_MISSION_TYPE_FENCE))
    item = client.expect("MISSION_ITEM_INT")
    assert item.command == M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION and item.param1 == 50 and item.x == lat
    client.send(client.enc.mission_clear_all_encode(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert client.expect("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    client.send(client.enc.mission_request_list_encode(1, 1, M.MAV_MISSION_TYPE_RALLY))
    assert client.expect("MISSION_COUNT").count == 0


@pytest.mark.parametrize(
    ("item", "error"),
    [
        (
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 31000, (0, 0, 0, 0), 473977420, 85455940, 5.0),
            M.MAV_MISSION_UNSUPPORTED,
        ),
        ((M.MAV_FRAME_LOCAL_NED, 16, (0, 0, 0, 0), 10, 10, -5.0), M.MAV_MISSION_UNSUPPORTED_FRAME),
        (
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, (0, 0, 0, 0), 990000000, 85455940, 5.0),
            M.MAV_MISSION_INVALID_PARAM5_X,
        ),
        (
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, (0, 0, 0, 0), 473977420, 85455940, math.nan),
            M.MAV_MISSION_INVALID_PARAM7,
        ),
        (
            (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, (-3, 0, 0, 0), 473977420, 85455940, 5.0),
            M.MAV_MISSION_INVALID_PARAM1,
        ),
    ],
)
def test_bad_mission_item_gets_the_error_that_names_it_and_keeps_the_old_plan(client: Client, item, error) -> None:
    good = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, (0, 0, 0, 0), 473977420 + 90, 85455940, 5.0)]
    assert upload(client, good).type == M.MAV_MISSION_ACCEPTED
    assert upload(client, [good[0], item]).type == error
    assert len(client.vehicle.autopilot.commander.mission) == 1


def hovering_client() -> Client:
    c = Client(seed=3).ready()
    c.vehicle.arm()
    c.vehicle.takeoff(5.0)
    c.vehicle.run_until(lambda: c.vehicle.mode is FlightMode.AUTO_LOITER, 20)
    return c


def test_attitude_and_rate_targets_reach_the_cascade() -> None:
    c = hovering_client()
    q = (math.cos(0.05), math.sin(0.05), 0.0, 0.0)  # 5.7 deg of roll
    c.send(c.enc.set_attitude_target_encode(0, 1, 1, 0b00000111, q, 0, 0, 0, 0.45))
    c.run(2)
    sp = c.vehicle.autopilot.commander.offboard_setpoint
    assert isinstance(sp, AttitudeSetpoint) and sp.thrust == pytest.approx(0.45)
    c.send(c.enc.set_attitude_target_encode(0, 1, 1, 0b10000000, (1, 0, 0, 0), 0, 0, 0.3, 0.45))
    c.run(2)
    sp = c.vehicle.autopilot.commander.offboard_setpoint
    assert isinstance(sp, RateSetpoint) and sp.rates_frd_rad_s[2] == pytest.approx(0.3)
    c.send(c.enc.set_attitude_target_encode(0, 1, 1, 0, (1, 0, 0, 0), 0, 0, 0, 1.7))
    c.run(2)
    assert c.ep.stats.refused == 1 and c.vehicle.autopilot.commander.offboard_setpoint is sp  # kept the good one


def test_global_setpoint_maps_through_the_origin() -> None:
    c = hovering_client()
    frame = c.ep.vehicle.frame()
    g = frame.to_geodetic(10.0, -4.0, 0.0)
    c.send(c.enc.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
           round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), 6.0, 0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    c.run(2)
    sp = c.vehicle.autopilot.commander.offboard_setpoint
    assert isinstance(sp, TrajectorySetpoint)
    n, e, d = sp.position_ned_m
    assert (n, e) == pytest.approx((10.0, -4.0), abs=0.02) and d == pytest.approx(c.ep.vehicle.home_local()[2] - 6.0)


def test_body_frame_velocity_is_rotated_by_heading() -> None:
    c = hovering_client()
    c.send(c.enc.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_BODY_NED, 0b110111000111,
           0, 0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
    c.run(1)  # decoded with the heading of that tick's estimate
    heading = yaw_from_quat(c.vehicle.estimate.quaternion)
    v = c.vehicle.autopilot.commander.offboard_setpoint.velocity_ned_m_s
    assert v[0] == pytest.approx(math.cos(heading), abs=1e-3) and v[1] == pytest.approx(math.sin(heading), abs=1e-3)


def test_an_unknown_parameter_is_counted_and_not_answered_as_px4_does(client: Client) -> None:
    """PX4's mavlink_parameters.cpp neither answers nor says anything of a name it does not have."""
    client.send(client.enc.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    got = client.run(50)
    assert not [m for m in got if m.get_type() == "PARAM_VALUE" or "PARAM" in getattr(m, "text", "")]
    assert client.ep.stats.refused == 1


def test_heartbeat_flags_follow_px4(client: Client) -> None:
    hb = client.expect("HEARTBEAT", 300)
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_AUTO_ENABLED | \
        M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED  # fmt: skip
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # AUTO.LOITER
    client.vehicle.arm()
    client.inbox.clear()
    hb = client.expect("HEARTBEAT", 300)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE


def test_heartbeat_reports_critical_during_a_failsafe() -> None:
    c = hovering_client()
    for _ in range(10):
        c.vehicle.set_velocity_ned(0.5, 0.0, 0.0, down_m=-5.0)
        c.run(12)
    assert c.vehicle.mode is FlightMode.OFFBOARD
    c.run(round(250 * (c.vehicle.params["COM_OF_LOSS_T"] + 0.3)))  # the setpoints stop
    c.inbox.clear()
    hb = c.expect("HEARTBEAT", 300)
    assert hb.system_status == M.MAV_STATE_CRITICAL and c.vehicle.mode is FlightMode.AUTO_RTL
    c.vehicle.hold()  # an operator takes over
    c.inbox.clear()
    assert c.expect("HEARTBEAT", 300).system_status == M.MAV_STATE_ACTIVE


def test_a_polled_udp_link_reads_only_what_the_poll_saw_and_loses_nothing() -> None:
    """A fleet worker polls all its sockets once a tick (one epoll); a link reads only when it has data."""
    import socket
    import time

    from mavfleet.autopilot.mavlink.links import ReadinessPoller, UdpLink

    link = UdpLink(("127.0.0.1", 0), ("127.0.0.1", 9), name="api")
    port = link._sock.getsockname()[1]
    poller = ReadinessPoller([link])
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        poller.poll()
        assert link.receive() == []  # nothing seen, no read
        for i in range(3):
            sender.sendto(bytes([i]), ("127.0.0.1", port))
        time.sleep(0.05)
        assert link.receive() == []  # arrived after the poll: read at the next one
        poller.poll()
        assert link.receive() == [b"\x00", b"\x01", b"\x02"]
        poller.poll()
        assert link.receive() == []
    finally:
        poller.close()
        sender.close()
        link.close()
    assert not link.gated


def test_an_endpoint_on_a_polled_link_answers_at_the_poll_after_its_command_arrived() -> None:
    """The endpoint skips a polled link the poll saw nothing on; what arrives later waits for the next poll."""
    import socket
    import time

    from mavfleet.autopilot.mavlink.links import ReadinessPoller, UdpLink

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    vehicle = SimVehicle("quad_x", seed=1, trace=False)
    link = UdpLink(("127.0.0.1", 0), gcs.getsockname(), name="gcs")
    ep = MavlinkEndpoint(vehicle.autopilot, 1, [link], truth=vehicle.sim.truth, rates_hz={})  # no streams
    poller = ReadinessPoller([link])
    enc, parser = M.MAVLink(None, srcSystem=255, srcComponent=190), M.MAVLink(None)

    def tick_and_hear() -> list:
        vehicle.tick()
        ep.update(vehicle.sim.time_us)
        heard = []
        while True:
            try:
                heard.extend(parser.parse_buffer(gcs.recv(65535)) or [])
            except BlockingIOError:
                return [m.get_type() for m in heard]

    try:
        poller.poll()
        assert "STATUSTEXT" in tick_and_hear()  # the boot's events; the link is read once until a poll sees data
        assert tick_and_hear() == []
        gcs.sendto(enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                           0, 0, 0, 0, 0, 0).pack(enc), link._sock.getsockname())  # fmt: skip
        time.sleep(0.05)
        assert tick_and_hear() == []  # it came after this tick's poll
        poller.poll()
        assert tick_and_hear() == ["AUTOPILOT_VERSION", "COMMAND_ACK"]
        assert ep.stats.frames_in == 1
        poller.poll()
        assert tick_and_hear() == []
    finally:
        poller.close()
        link.close()
        gcs.close()


def _udp_stream(coalesce: bool, ticks: int) -> list[bytes]:
    """The datagrams a GCS socket receives from a vehicle's UDP link over `ticks` control ticks, with the
    default streams and a parameter list asked for."""
    import socket

    from mavfleet.autopilot.mavlink.links import UdpLink

    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setblocking(False)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
    vehicle = SimVehicle("quad_x", seed=3, trace=False)
    link = UdpLink(("127.0.0.1", 0), gcs.getsockname(), name="gcs", coalesce=coalesce)
    ep = MavlinkEndpoint(vehicle.autopilot, 1, [link], truth=vehicle.sim.truth)
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    datagrams = []
    try:
        for tick in range(ticks):
            if tick == 10:
                gcs.sendto(enc.param_request_list_encode(1, 1).pack(enc), link._sock.getsockname())
            vehicle.tick()
            ep.update(vehicle.sim.time_us)
            while True:
                try:
                    datagrams.append(gcs.recv(65535))
                except BlockingIOError:
                    break
    finally:
        link.close()
        gcs.close()
    return datagrams


def test_a_udp_link_sends_a_ticks_frames_in_few_datagrams_of_whole_frames() -> None:
    """The frames of one endpoint update share datagrams of at most MAX_DATAGRAM_BYTES, each holding whole
    frames: the bytes a GCS reads are those of a frame per datagram (PX4's way), in the same order."""
    from mavfleet.autopilot.mavlink.links import MAX_DATAGRAM_BYTES

    packed, single = _udp_stream(True, 500), _udp_stream(False, 500)
    assert b"".join(packed) == b"".join(single)  # the same frames, sequence numbers and order
    parser = M.MAVLink(None)
    frames = [m for d in single for m in parser.parse_buffer(d) or []]
    assert len(frames) == len(single) > 200 and {m.get_type() for m in frames} >= {"HEARTBEAT", "PARAM_VALUE"}
    assert all(m.get_type() != "BAD_DATA" for m in frames)
    assert len(packed) < len(single) / 2  # the default streams fall due together
    assert max(map(len, packed)) <= MAX_DATAGRAM_BYTES
    for d in packed:  # each datagram whole frames: a parser that starts afresh on it takes them all
        fresh = M.MAVLink(None)
        assert all(m.get_type() != "BAD_DATA" for m in fresh.parse_buffer(d) or []) and fresh.buf_len() == 0


def test_a_udp_link_packs_frames_into_datagrams_of_at_most_max_datagram_bytes() -> None:
    """Whole frames, in order, each datagram as full as the next frame allows."""
    import socket

    from mavfleet.autopilot.mavlink.links import MAX_DATAGRAM_BYTES, UdpLink

    frames = [bytes([i]) * (20 + 37 * i % 261) for i in range(40)]  # 20 to 280 bytes, a frame's range
    expected, batch = [], b""
    for f in frames:
        if len(batch) + len(f) > MAX_DATAGRAM_BYTES:
            expected.append(batch)
            batch = b""
        batch += f
    expected.append(batch)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(1.0)
    link = UdpLink(("127.0.0.1", 0), rx.getsockname(), name="gcs")
    try:
        link.send_frames(frames)
        received = [rx.recv(65535) for _ in expected]
        rx.settimeout(0.05)
        with pytest.raises(TimeoutError):
            rx.recv(65535)
    finally:
        link.close()
        rx.close()
    assert received == expected and len(expected) == 5  # 6170 bytes
    assert all(len(d) <= MAX_DATAGRAM_BYTES for d in received)
