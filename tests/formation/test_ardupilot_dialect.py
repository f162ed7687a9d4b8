"""The daemon's ArduPilot Copter dialect against a double that answers as ArduCopter does (tests/formation/
ardupilot_double.py, each behaviour cited there from ArduPilot's source), over real UDP sockets and pymavlink."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.formation.daemon import FormationDaemon, FormationError
from mavfleet.formation.dialects import CopterMode
from mavfleet.formation.vehicle_client import MavutilLink, VehicleClient
from mavfleet.logs.geodesy import LocalTangentPlane
from mavfleet.tools.scenario import load_scenario
from tests.formation.ardupilot_double import ArduCopterDouble

TINY = Path(__file__).parents[1] / "scenarios" / "tiny.toml"
DT = 0.02  # s of the doubles' time per loop


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(doubles_kw: dict[int, dict], until_s: float = 90.0):
    """The tiny mission's two vehicles as ArduCopter doubles (keyword overrides per id), the daemon polled on the
    doubles' clock; the daemon, its log and the doubles once it is done (or until_s)."""
    scenario = load_scenario(TINY)
    spec = scenario.formation
    plane = LocalTangentPlane(scenario.simulation.origin)
    doubles, clients = {}, {}
    for v in spec.vehicles:
        port = free_udp_port()
        lat, lon, alt = plane.to_lat_lon_alt(*scenario.simulation.vehicle(v.id).start_ned_m, 0.0)
        kw = {"origin": (round(lat * 1e7), round(lon * 1e7), round(alt * 1000)), **doubles_kw.get(v.id, {})}
        clients[v.id] = VehicleClient(MavutilLink(f"udpin://127.0.0.1:{port}"), v.id, url=f"udpin://127.0.0.1:{port}")
        doubles[v.id] = ArduCopterDouble(port, sysid=v.id, **kw)
    log: list[str] = []
    daemon = FormationDaemon(spec, clients, log=log.append)
    t = 0.0
    try:
        while t < until_s and not daemon.done:
            for d in doubles.values():
                d.step(DT)
            t += DT
            daemon.poll(t)
    finally:
        for d in doubles.values():
            d.close()
        for c in clients.values():
            c.link.close()
    return daemon, log, doubles


def test_the_daemon_flies_arducopters_through_setup_takeoff_mission_and_landing() -> None:
    # V1's boot ends ("ArduPilot Ready") after its EKF has a position: the GUIDED set before is lost, set again
    daemon, log, doubles = fly({1: {"ready_s": 4.0, "ekf_ready_s": 3.0}})
    assert daemon.done, log
    v1, v2 = doubles[1], doubles[2]
    assert "ArduPilot Ready" in v1.texts
    assert any("vehicle 1 (udpin://127.0.0.1:" in line and "connected to ArduPilot Copter" in line for line in log)
    assert any(line == "vehicle 1: armed in GUIDED, taking off to 2.0 m" for line in log), log
    set_modes = [r for c, r in v1.acks if c == M.MAV_CMD_DO_SET_MODE]
    assert set_modes.count(M.MAV_RESULT_ACCEPTED) >= 3  # GUIDED, again after the boot reset it, then LAND
    for d in (v1, v2):
        takeoffs = [r for c, r in d.acks if c == M.MAV_CMD_NAV_TAKEOFF]
        assert takeoffs and takeoffs[-1] == M.MAV_RESULT_ACCEPTED
        flown = [mask for mask, _ in d.targets if mask & 0b111 == 0b111 and not mask & 0b111000]
        assert len(flown) > 50  # the mission's velocity-only targets (ArduCopter ignores a partial position)
        assert d.mode == CopterMode.LAND and not d.armed and d.position[2] == 0.0  # landed in LAND, disarmed
    # the transit to the far end flown at the reference's 2 m (the daemon holds the altitude ArduCopter is not given)
    transit = [p for p in v1.track if 1.0 < p[0] < 3.0]
    assert transit and all(abs(-p[2] - 2.0) < 0.2 for p in transit), (
        min(p[2] for p in transit),
        max(p[2] for p in transit),
    )
    # where the vehicles went: the reference's far end (4, 0), and V2 offset_m (2, 2) behind V1, in the shared frame
    assert abs(v1.position[0] - 4.0) < 0.3 and abs(v1.position[1]) < 0.3, v1.position
    v2_shared = (v2.position[0] - 2.0, v2.position[1] - 2.0)  # its EKF origin stands at (-2, -2)
    assert abs(v2_shared[0] - 2.0) < 0.3 and abs(v2_shared[1] + 2.0) < 0.3, v2_shared


def test_a_prearm_refusal_is_reported_with_arducopters_own_words() -> None:
    with pytest.raises(FormationError, match=r"vehicle 2 \(udpin://.*\): arming failed for 30 s \(.*PreArm: "
                                             r"Battery below minimum arming voltage"):  # fmt: skip
        fly({2: {"prearm_failure": "Battery below minimum arming voltage"}}, until_s=60.0)


def test_an_autopilot_without_a_dialect_is_named() -> None:
    with pytest.raises(FormationError, match=r"vehicle 1 .*: its autopilot is MAV_AUTOPILOT_GENERIC \(0\): the "
                                             r"daemon speaks PX4's and ArduPilot's"):  # fmt: skip
        fly({1: {"autopilot": M.MAV_AUTOPILOT_GENERIC}}, until_s=10.0)


def test_one_formation_mixes_our_px4_vehicle_and_an_arducopter() -> None:
    """V1 is our autopilot (PX4's dialect) in a lockstep fleet, V2 an ArduCopter double on UDP: one daemon, one
    clock (the fleet's), each vehicle asked in its own autopilot's words."""
    from mavfleet.logs.geodesy import LocalTangentPlane
    from mavfleet.sitl.lockstep import LockstepFleet, LockstepVehicle

    scenario = load_scenario(TINY)
    sim, spec = scenario.simulation, scenario.formation
    fleet = LockstepFleet([LockstepVehicle(1, sim.home(1), sim.seed(1), sim.setup(1))])
    port = free_udp_port()
    lat, lon, alt = LocalTangentPlane(sim.origin).to_lat_lon_alt(*sim.vehicle(2).start_ned_m, 0.0)
    copter = ArduCopterDouble(port, sysid=2, origin=(round(lat * 1e7), round(lon * 1e7), round(alt * 1000)))
    clients = {
        1: VehicleClient(fleet.peer_link(1), 1, url="memory://vehicle1"),
        2: VehicleClient(MavutilLink(f"udpin://127.0.0.1:{port}"), 2, url=f"udpin://127.0.0.1:{port}"),
    }
    log: list[str] = []
    daemon = FormationDaemon(spec, clients, log=log.append)
    try:
        while not daemon.done and fleet.time_s < 120.0:
            fleet.step()
            if fleet.time_us % 20_000 == 0:
                copter.step(DT)
            daemon.poll(fleet.time_s)
    finally:
        copter.close()
        clients[2].link.close()
        fleet.close()
    assert daemon.done, log[-5:]
    assert {r.spec.id: r.dialect.name for r in daemon.runners} == {1: "PX4", 2: "ArduPilot Copter"}
    assert "vehicle 1: armed in OFFBOARD, ready" in log and "vehicle 2: took off, ready" in log
    assert not fleet.vehicle(1).armed and copter.mode == CopterMode.LAND and not copter.armed  # both landed
    v1 = fleet.truth(1).position_ned_m  # in V1's home frame, which is the shared frame's origin here
    v2 = (copter.position[0] - 2.0, copter.position[1] - 2.0)  # V2's EKF origin stands at (-2, -2)
    assert abs(v1[0] - 4.0) < 0.5 and abs(v1[1]) < 0.5, v1
    assert abs(v2[0] - (v1[0] - 2.0)) < 0.5 and abs(v2[1] - (v1[1] - 2.0)) < 0.5, (v1, v2)  # in its slot


def test_the_daemon_waits_for_an_ekf_as_slow_as_arducopters_on_our_physics() -> None:
    # genuine ArduCopter 4.7 on the JSON port sets its origin about 19 s after boot and uses its GPS at about 40 s
    # (tests/interop/test_ardupilot_sitl.py): the daemon asks for the position until then, past its 30 s for a step
    daemon, log, doubles = fly({1: {"ekf_ready_s": 42.0}, 2: {"ekf_ready_s": 41.0}}, until_s=150.0)
    assert daemon.done, log
    assert any("vehicle 1 (udpin://127.0.0.1:" in line and "connected to ArduPilot Copter" in line for line in log)
    assert all(d.mode == CopterMode.LAND and not d.armed for d in doubles.values())
