"""The daemon's MAVLink client: what it decodes and what it leaves alone."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from mavfleet.formation.vehicle_client import _unused_single_frame, mavutil_address


def test_the_daemon_client_skips_only_whole_frames_it_never_reads() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    vfr = mavlink.MAVLink_vfr_hud_message(1.0, 1.0, 90, 50, 5.0, 0.0).pack(mav)
    lpn = mavlink.MAVLink_local_position_ned_message(10, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0).pack(mav)
    assert _unused_single_frame(vfr)  # VFR_HUD: the daemon does not use it
    assert not _unused_single_frame(lpn)
    assert not _unused_single_frame(vfr + lpn)  # two frames in one datagram go to the parser
    assert not _unused_single_frame(vfr[:-3])  # a cut frame goes to the parser (and is counted there)


def test_mavsdk_style_urls_become_mavutil_addresses() -> None:
    assert mavutil_address("udpin://0.0.0.0:14540") == "udpin:0.0.0.0:14540"
    assert mavutil_address("udpout://10.0.0.2:14550") == "udpout:10.0.0.2:14550"
    assert mavutil_address("tcp://127.0.0.1:5760") == "tcp:127.0.0.1:5760"
    assert mavutil_address("serial:///dev/ttyACM0:57600") == "/dev/ttyACM0,57600"
    assert mavutil_address("udpin:0.0.0.0:14540") == "udpin:0.0.0.0:14540"  # mavutil's own form passes
