"""The daemon's MAVLink client: what it decodes and what it leaves alone."""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.autopilot.mavlink.links import MemoryLink
from mavfleet.formation.vehicle_client import (
    RECONNECT_S,
    MavutilLink,
    VehicleClient,
    _without_unused_frames,
    mavutil_address,
)


def test_the_daemon_client_skips_only_whole_frames_it_never_reads() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    vfr = mavlink.MAVLink_vfr_hud_message(1.0, 1.0, 90, 50, 5.0, 0.0).pack(mav)
    lpn = mavlink.MAVLink_local_position_ned_message(10, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav)
    signer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = bytes(range(32)), True
    signed_vfr = mavlink.MAVLink_vfr_hud_message(1.0, 1.0, 90, 50, 5.0, 0.0).pack(signer)
    assert _without_unused_frames(vfr) == (b"", [mavlink.MAVLINK_MSG_ID_VFR_HUD])  # VFR_HUD: the daemon does not use it
    assert _without_unused_frames(lpn) == (lpn, [])
    assert _without_unused_frames(vfr + lpn + signed_vfr + lpn) == (
        lpn + lpn,
        [mavlink.MAVLINK_MSG_ID_VFR_HUD] * 2,
    )  # a datagram of several
    for whole in (vfr[:-3], vfr + lpn[:-3], vfr + b"\0" + lpn, b"\xfe" + vfr[1:]):  # cut, bytes between, MAVLink 1
        assert _without_unused_frames(whole) == (whole, [])  # for the parser, which counts what is wrong


def test_mavsdk_style_urls_become_mavutil_addresses() -> None:
    assert mavutil_address("udpin://0.0.0.0:14540") == "udpin:0.0.0.0:14540"
    assert mavutil_address("udpout://10.0.0.2:14550") == "udpout:10.0.0.2:14550"
    assert mavutil_address("tcp://127.0.0.1:5760") == "tcp:127.0.0.1:5760"
    assert mavutil_address("serial:///dev/ttyACM0:57600") == "/dev/ttyACM0,57600"
    assert mavutil_address("udpin:0.0.0.0:14540") == "udpin:0.0.0.0:14540"  # mavutil's own form passes


def test_only_a_resend_of_the_same_command_raises_its_confirmation() -> None:
    """An autopilot answers a raised confirmation without doing the command again (the command protocol):
    SET_MESSAGE_INTERVAL for another message, or another rate, is a new command and goes at 0."""
    daemon_end, vehicle_end = MemoryLink.pair()
    client = VehicleClient(daemon_end, sysid=1)
    parser = mavlink.MAVLink(None)

    def sent() -> list[tuple[float, float, int]]:
        return [
            (m.param1, m.param2, m.confirmation) for data in vehicle_end.receive() for m in parser.parse_buffer(data)
        ]

    client.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
    client.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
    client.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 50.0)
    client.stop_stream(mavlink.MAVLINK_MSG_ID_ATTITUDE)
    client.land()
    client.land()
    # NAV_LAND's NaN parameters (position unset) are the same parameters
    assert sent() == [(32, 20000, 0), (30, 20000, 0), (30, 20000, 1), (30, -1, 0), (0, 0, 0), (0, 0, 1)]


def test_a_tcp_link_the_vehicle_closes_is_dialled_again_without_a_busy_loop(capfd) -> None:
    """ArduPilot SITL serves MAVLink on TCP 5760 + 10 i; when it exits or restarts its end closes. The link stops
    waiting on that socket (pymavlink's recv would say "EOF on TCP socket" on every call of a busy loop) and dials
    the port again a second later, as MAVProxy's --autoreconnect does."""
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 3, 81, 0, 3, 3).pack(mavlink.MAVLink(None, 1, 1))
    with socket.create_server(("127.0.0.1", 0)) as server:
        link = MavutilLink(f"tcp://127.0.0.1:{server.getsockname()[1]}")
        vehicle, _ = server.accept()
        vehicle.sendall(heartbeat)
        vehicle.close()  # the vehicle's end closes after one heartbeat
        got, t0 = [], time.monotonic()
        while link.fileno() is not None and time.monotonic() - t0 < 2:
            got += link.receive()
        assert b"".join(got) == heartbeat and link.fileno() is None
        assert [link.receive() for _ in range(1000)] == [[]] * 1000  # nothing to wait on, nothing read, no dial yet
        time.sleep(RECONNECT_S)
        link.receive()  # dials again
        assert link.reconnects == 1 and link.fileno() is not None
        vehicle, _ = server.accept()
        vehicle.sendall(heartbeat)
        got, t0 = [], time.monotonic()
        while not got and time.monotonic() - t0 < 2:
            got += link.receive()
        assert b"".join(got) == heartbeat
        vehicle.close()
        link.close()
    assert "EOF" not in capfd.readouterr().out
