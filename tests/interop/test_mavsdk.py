"""MAVSDK (the native C++ library, `mavsdk` package) flies two fleet vehicles end to end."""

from __future__ import annotations

import math
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionNedYaw
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FlightMode, Telemetry

from tests.interop.conftest import fleet_process

EARTH_M_PER_DEG = 111_320.0
FIRST = 134  # the fleets' first instance: sysids 135.., API ports 14674.., clear of a user's 14540


class Drone:
    """One MAVSDK connection and its plugins."""

    def __init__(self, port: int) -> None:
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        self.system = self.mavsdk.first_autopilot(15.0)
        assert self.system is not None, f"no autopilot on udpin {port}"
        self.action = Action(self.system)
        self.telemetry = Telemetry(self.system)
        self.param = Param(self.system)
        self.offboard = Offboard(self.system)
        self.mission = Mission(self.system)

    def close(self) -> None:
        self.mavsdk.destroy()


def wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    return lat + north_m / EARTH_M_PER_DEG, lon + east_m / (EARTH_M_PER_DEG * math.cos(math.radians(lat)))


def horizontal_m(a, b) -> float:
    dn = (a.latitude_deg - b.latitude_deg) * EARTH_M_PER_DEG
    de = (a.longitude_deg - b.longitude_deg) * EARTH_M_PER_DEG * math.cos(math.radians(a.latitude_deg))
    return math.hypot(dn, de)


def fly_everything(fleet, drones: list[Drone]) -> None:
    """The whole MAVSDK flight: both vehicles, arm, takeoff, goto, offboard, mission, RTL, land."""
    w = fleet.wall
    a, b = drones
    assert a.system.get_system_id() == FIRST + 1 and b.system.get_system_id() == FIRST + 2
    for d in drones:
        wait(d.telemetry.health_all_ok, w(10), "health_all_ok")
        assert d.telemetry.health().is_armable
        assert not d.telemetry.armed() and not d.telemetry.in_air()
        assert d.telemetry.flight_mode() == FlightMode.HOLD

    # parameters round-trip, with the type PX4 uses; a bad value is refused
    a.param.set_param_float("MIS_TAKEOFF_ALT", 5.0)
    assert a.param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(5.0)
    assert a.param.get_param_int("IMU_GYRO_RATEMAX") == 250
    with pytest.raises(ParamError):
        a.param.set_param_float("MPC_TILTMAX_AIR", 150.0)
    assert a.param.get_param_float("MPC_TILTMAX_AIR") == pytest.approx(45.0)
    # what QGroundControl's setup page and MAVSDK's Info and Calibration plugins read: the vehicle is set up as
    # PX4 SITL's is (get_param_int of a REAL32 parameter, or the other way round, fails with WrongType)
    assert a.param.get_param_int("SYS_AUTOSTART") == 4001
    assert [a.param.get_param_int(f"CAL_{s}0_ID") for s in ("ACC", "GYRO", "MAG")] == [1310988, 1310988, 197388]
    assert a.param.get_param_int("COM_RC_IN_MODE") == 1 and a.param.get_param_int("BAT1_N_CELLS") == 4
    assert a.param.get_param_float("BAT1_V_CHARGED") == pytest.approx(4.05)
    a.param.set_param_int("COM_FLTMODE1", 2)  # kept and read back, as PX4 keeps it
    assert a.param.get_param_int("COM_FLTMODE1") == 2

    # vehicle 2: arm, take off, land, disarm
    b.action.set_takeoff_altitude(3.0)
    b.action.arm()
    assert wait(b.telemetry.armed, w(2), "armed")
    b.action.takeoff()
    wait(lambda: b.telemetry.in_air() and b.telemetry.position().relative_altitude_m > 2.8, w(12), "vehicle 2 at 3 m")

    # vehicle 1: arm, take off to 5 m, go to a point 10 m north
    a.action.arm()
    a.action.takeoff()
    wait(lambda: a.telemetry.flight_mode() == FlightMode.TAKEOFF, w(2), "TAKEOFF mode")
    wait(lambda: a.telemetry.position().relative_altitude_m > 4.8, w(12), "vehicle 1 at 5 m")
    wait(lambda: a.telemetry.flight_mode() == FlightMode.HOLD, w(5), "HOLD after takeoff")
    assert a.telemetry.in_air()
    home = a.telemetry.home()
    lat, lon = offset(home.latitude_deg, home.longitude_deg, 10.0, 0.0)
    a.action.goto_location(lat, lon, home.absolute_altitude_m + 5.0, 0.0)
    wait(lambda: horizontal_m(a.telemetry.position(), _at(lat, lon)) < 0.5, w(15), "goto target")

    b.action.land()
    wait(lambda: not b.telemetry.in_air(), w(20), "vehicle 2 landed")
    b.action.disarm()
    wait(lambda: not b.telemetry.armed(), w(5), "vehicle 2 disarmed")

    # offboard: refused without a setpoint, accepted with one; fly a 5 m square
    with pytest.raises(OffboardError):
        a.offboard.start()
    pv = a.telemetry.position_velocity_ned().position
    a.offboard.set_position_ned(PositionNedYaw(pv.north_m, pv.east_m, -5.0, 0.0))
    a.offboard.start()
    wait(lambda: a.telemetry.flight_mode() == FlightMode.OFFBOARD, w(3), "OFFBOARD")
    for dn, de in ((5, 0), (5, 5), (0, 5), (0, 0)):
        target = PositionNedYaw(pv.north_m + dn, pv.east_m + de, -5.0, 0.0)
        a.offboard.set_position_ned(target)

        def there(t=target) -> bool:
            p = a.telemetry.position_velocity_ned().position
            return math.hypot(p.north_m - t.north_m, p.east_m - t.east_m) < 0.3

        wait(there, w(15), f"offboard corner {dn},{de}")
    a.offboard.stop()
    wait(lambda: a.telemetry.flight_mode() == FlightMode.HOLD, w(3), "HOLD after offboard")

    # mission: a 4-waypoint square, flown to the end
    items = []
    for dn, de in ((8, 0), (8, 8), (0, 8), (0, 0)):
        ilat, ilon = offset(home.latitude_deg, home.longitude_deg, dn, de)
        items.append(MissionItem(latitude_deg=ilat, longitude_deg=ilon, relative_altitude_m=5.0, speed_m_s=4.0,
                                 is_fly_through=False, loiter_time_s=0.5, acceptance_radius_m=0.5))  # fmt: skip
    a.mission.upload_mission(MissionPlan(items))
    downloaded = a.mission.download_mission()
    assert len(downloaded.mission_items) == 4
    assert downloaded.mission_items[1].latitude_deg == pytest.approx(items[1].latitude_deg, abs=1e-7)
    a.mission.start_mission()
    wait(lambda: a.telemetry.flight_mode() == FlightMode.MISSION, w(3), "MISSION")
    wait(a.mission.is_mission_finished, w(60), "mission finished")
    progress = a.mission.mission_progress()
    assert progress.current == progress.total == 4

    # return to launch: lands at home and disarms
    a.action.return_to_launch()
    wait(lambda: a.telemetry.flight_mode() == FlightMode.RETURN_TO_LAUNCH, w(3), "RTL")
    wait(lambda: not a.telemetry.armed(), w(60), "landed and disarmed after RTL")
    assert not a.telemetry.in_air()
    assert horizontal_m(a.telemetry.position(), home) < 0.5


def _at(lat: float, lon: float):
    class P:
        latitude_deg, longitude_deg = lat, lon

    return P()


def run_flight(tmp_path, speed: float) -> float:
    with fleet_process(tmp_path, "--count", "2", "--first-instance", str(FIRST), speed=speed) as fleet:
        drones = [Drone(14540 + FIRST), Drone(14541 + FIRST)]
        try:
            t0 = time.monotonic()
            fly_everything(fleet, drones)
            return time.monotonic() - t0
        finally:
            for d in drones:
                d.close()


def test_mavsdk_flies_two_vehicles_at_5x(tmp_path) -> None:
    run_flight(tmp_path, 5.0)


@pytest.mark.slow
def test_mavsdk_flies_two_vehicles_at_1x_and_5x_is_five_times_faster(tmp_path) -> None:
    slow = run_flight(tmp_path / "1x", 1.0)
    fast = run_flight(tmp_path / "5x", 5.0)
    assert fast < slow / 3.5, (slow, fast)


def test_gcs_and_mavsdk_are_served_at_once(tmp_path) -> None:
    from tests.interop.conftest import TEST_GCS_PORT, mavutil_connection

    with fleet_process(tmp_path, "--count", "1", "--first-instance", str(FIRST + 2), speed=5.0) as fleet:
        drone = Drone(14540 + FIRST + 2)
        gcs = mavutil_connection(f"udpin:127.0.0.1:{TEST_GCS_PORT}")
        try:
            assert gcs.wait_heartbeat(timeout=10)
            wait(drone.telemetry.health_all_ok, fleet.wall(10), "health_all_ok")
            drone.action.arm()
            wait(lambda: drone.telemetry.armed(), fleet.wall(2), "MAVSDK sees armed")
            hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5, condition="HEARTBEAT.base_mode & 128")
            assert hb is not None, "the GCS never saw the vehicle armed"
            gcs.mav.param_request_read_send(FIRST + 3, 1, b"MPC_XY_VEL_MAX", -1)
            pv = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            assert pv.param_value == pytest.approx(12.0)
            assert drone.param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(12.0)
            drone.action.disarm()
        finally:
            gcs.close()
            drone.close()
