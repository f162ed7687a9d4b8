"""Two fleets on one machine, and the TCP (tcpin) endpoint option."""

from __future__ import annotations

from pathlib import Path

from tests.interop.conftest import fleet_process, mavutil_connection


def test_the_fleet_says_when_its_vehicles_run_and_they_answer_at_once(tmp_path: Path) -> None:
    """The line a user (or a script) waits for: printed after the table, once every worker has built its vehicles
    and their clocks run; a client listening then hears each vehicle without waiting for it to start."""
    listeners = [mavutil_connection(f"udpin:127.0.0.1:{14540 + i}") for i in (36, 37)]
    try:
        with fleet_process(tmp_path, "--count", "2", "--first-instance", "36") as fleet:
            table, running = fleet.output().split("Ctrl-C stops", 1)
            assert "mavfleet sitl: 2 vehicles running" in running and "  36    37" in table, fleet.output()
            for m, sysid in zip(listeners, (37, 38), strict=True):
                hb = m.wait_heartbeat(timeout=2)  # heartbeats are 1 Hz from boot: the first is due at once
                assert hb is not None and hb.get_srcSystem() == sysid
    finally:
        for m in listeners:
            m.close()


def test_second_fleet_with_first_instance_does_not_collide_and_tcp_serves(tmp_path: Path) -> None:
    with (
        fleet_process(tmp_path / "a", "--count", "1", "--first-instance", "30", "--tcp", "5790", speed=2.0),
        fleet_process(tmp_path / "b", "--count", "2", "--first-instance", "31", speed=2.0),
    ):
        for port, sysid in ((14570, 31), (14571, 32), (14572, 33)):
            m = mavutil_connection(f"udpin:127.0.0.1:{port}")
            hb = m.wait_heartbeat(timeout=10)
            assert hb is not None and hb.get_srcSystem() == sysid
            m.close()
        tcp = mavutil_connection("tcp:127.0.0.1:5820")  # 5790 + instance 30
        try:
            hb = tcp.wait_heartbeat(timeout=10)
            assert hb is not None and hb.get_srcSystem() == 31
            tcp.mav.param_request_read_send(31, 1, b"MPC_XY_VEL_MAX", -1)
            pv = tcp.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert pv is not None and abs(pv.param_value - 12.0) < 1e-6
        finally:
            tcp.close()


def test_in_a_fleet_of_41_a_client_listens_on_the_api_port_of_the_41st_and_is_answered(tmp_path: Path) -> None:
    """Instance 190's API port, 14540+190, is where instance 150 would have bound its API link (14580+150): a
    MAVSDK-style listener on 0.0.0.0 there gets 190's heartbeat and its answer to a parameter request, and the
    table says where 150 sends from instead."""
    with fleet_process(tmp_path, "--count", "41", "--first-instance", "150", speed=1.0) as fleet:
        m = mavutil_connection("udpin:0.0.0.0:14730")
        try:
            hb = m.wait_heartbeat(timeout=15)
            assert hb is not None and hb.get_srcSystem() == 191
            m.mav.param_request_read_send(191, 1, b"MPC_XY_VEL_MAX", -1)
            pv = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert pv is not None and pv.get_srcSystem() == 191 and abs(pv.param_value - 12.0) < 1e-6
        finally:
            m.close()
        assert "24730 -> 14690" in fleet.output() and "14770 -> 14730" in fleet.output()
