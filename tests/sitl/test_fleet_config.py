"""`mavfleet sitl` refuses bad options before anything starts, naming the option and value."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from mavfleet.sitl import GeodeticPoint
from mavfleet.sitl.fleet_config import FleetConfig
from tests.interop.conftest import sitl_command


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"count": 0}, "count must be in"),
        ({"speed": 0.0}, "speed must be in"),
        ({"speed": float("nan")}, "speed must be in"),
        ({"spacing_m": -1.0}, "spacing_m must be in"),
        ({"count": 10, "first_instance": 250}, "first_instance must leave"),
        ({"airframe": "no_such_frame"}, "airframe 'no_such_frame' not found"),
        ({"record": "/nonexistent/folder/x.mcap"}, "record /nonexistent/folder/x.mcap"),
    ],
)
def test_bad_fleet_options_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FleetConfig(**kwargs)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--count", "0"], "--count must be in [1, 254], got 0"),
        (["--physics-rate", "300"], "--physics-rate 300: must be a multiple of the control rate"),
        (["--hil", "--tcp", "5760"], "--hil: --tcp is not supported with an external flight controller"),
    ],
)
def test_the_command_line_names_its_own_options_in_the_fleets_errors(options: list[str], message: str) -> None:
    done = subprocess.run([*sitl_command(), *options], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert "Traceback" not in done.stderr


def test_ports_sysids_and_homes_follow_px4_sitl(tmp_path: Path) -> None:
    cfg = FleetConfig(count=3, first_instance=2, spacing_m=4.0, home=GeodeticPoint(47.0, 8.0, 400.0),
                      record=str(tmp_path / "x.mcap"))  # fmt: skip
    assert cfg.instances() == [2, 3, 4]
    assert [cfg.sysid(i) for i in cfg.instances()] == [3, 4, 5]
    assert cfg.api_ports(3) == (14583, 14543) and cfg.gcs_ports(3) == (18573, 14550)
    first, second = cfg.vehicle_home(2), cfg.vehicle_home(3)
    assert first == GeodeticPoint(47.0, 8.0, 400.0)
    assert second.lat_deg == pytest.approx(47.0) and second.lon_deg > 8.0  # 4 m east


@pytest.mark.parametrize(("argv", "coalesce"), [([], True), (["--frame-per-datagram"], False)])
def test_frame_per_datagram_gives_udp_links_that_send_each_frame_alone(argv: list[str], coalesce: bool) -> None:
    """`mavfleet sitl --frame-per-datagram`: every UDP frame its own datagram, as PX4 sends them."""
    import argparse

    from mavfleet.sitl.fleet_vehicles import open_links
    from mavfleet.tools.sitl_cli import add_arguments

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(argv)
    cfg = FleetConfig(count=1, first_instance=226, frame_per_datagram=args.frame_per_datagram)
    links = open_links(cfg, 226)
    try:
        assert [(link.name, link.coalesce) for link in links] == [("api", coalesce), ("gcs", coalesce)]
    finally:
        for link in links:
            link.close()


def test_past_40_vehicles_no_api_link_sends_from_another_vehicles_api_port() -> None:
    """With PX4's bases, instance i's API link would bind 14580+i, the API port 14540+(i+40) of instance i+40: in a
    fleet of 41 or more that link would take i+40's telemetry, and a MAVSDK for i+40 could not listen there."""
    cfg = FleetConfig(count=128)
    local = {cfg.api_ports(i)[0] for i in cfg.instances()}
    remote = {cfg.api_ports(i)[1] for i in cfg.instances()}
    assert len(local) == len(remote) == 128 and not local & remote
    assert cfg.api_ports(0) == (24580, 14540) and cfg.api_ports(88) == (14668, 14628)  # 128 has no instance 88+40
    assert all(
        cfg.api_ports(i) == (14580 + i, 14540 + i) for i in range(40) if i != 10 for cfg in [FleetConfig(count=40)]
    )


def test_instance_10_sends_its_api_link_to_24550_where_the_daemon_listens_and_no_gcs_frame_arrives() -> None:
    """14540+10 is 14550, where every vehicle's GCS link sends: a client listening there for vehicle 11 took every
    vehicle's GCS telemetry and answered the last sender. Real sockets: the links of instances 0 and 10, and a
    listener where the formation daemon listens for vehicle 11 by default."""
    import socket

    from mavfleet.formation.spec import VehicleSpec
    from mavfleet.sitl.fleet_vehicles import open_links

    cfg = FleetConfig(count=12)
    assert cfg.api_ports(10) == (14590, 24550) and cfg.api_ports(9) == (14589, 14549) and cfg.gcs_ports(10)[1] == 14550
    url = VehicleSpec(id=11, leader=0, offset_m=(0.0, 0.0), start_ned_m=(0.0, 0.0)).connection_url()
    assert url == "udpin://0.0.0.0:24550"
    links = open_links(cfg, 0) + open_links(cfg, 10)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        listener.bind(("0.0.0.0", int(url.rsplit(":", 1)[1])))
        listener.settimeout(0.5)
        for link in links:
            if link.name == "gcs":
                link.send(b"GCS telemetry")
        links[2].send(b"frames of instance 10")
        assert listener.recvfrom(100) == (b"frames of instance 10", ("127.0.0.1", 14590))
        with pytest.raises(TimeoutError):
            listener.recvfrom(100)
    finally:
        listener.close()
        for link in links:
            link.close()


def test_a_listener_on_the_api_port_of_instance_i_plus_40_gets_its_frames_and_instance_i_none() -> None:
    """Real sockets: the fleet's links for instances 180 and 220 of a 41-vehicle fleet, and a MAVSDK-style listener
    on 0.0.0.0 at 220's API port (14760, which 180 would have bound as 14580+180)."""
    import socket
    import time

    from mavfleet.sitl.fleet_vehicles import open_links

    cfg = FleetConfig(count=41, first_instance=180)
    low, high = open_links(cfg, 180), open_links(cfg, 220)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        listener.bind(("0.0.0.0", 14540 + 220))
        listener.settimeout(2.0)
        high[0].send(b"frames of instance 220")
        assert listener.recvfrom(100) == (b"frames of instance 220", ("127.0.0.1", 14580 + 220))
        time.sleep(0.05)
        assert low[0].receive() == [] and low[0].local == ("127.0.0.1", 24580 + 180)
    finally:
        listener.close()
        for link in low + high:
            link.close()
