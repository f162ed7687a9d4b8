"""The geofence: checked at upload (PX4's MISSION_ACK errors), enforced in flight with GF_ACTION, and
uploaded by MAVSDK's geofence plugin against a live vehicle."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot import FlightMode
from mavfleet.autopilot.geofence import inside_polygon, self_intersects
from mavfleet.autopilot.setpoints import TrajectorySetpoint
from tests.autopilot.test_endpoint import Client, upload
from tests.conformance.px4 import events
from tests.interop.conftest import fleet_process

LAT, LON = 473977420, 85455940
DEG_PER_M = 1e7 / 111_320.0  # 1e-7 degrees of latitude per metre
FENCE = M.MAV_MISSION_TYPE_FENCE


def vertex(north_m: float, east_m: float, count: int, kind: int = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION):
    lon_scale = DEG_PER_M / math.cos(math.radians(LAT / 1e7))
    return (M.MAV_FRAME_GLOBAL_INT, kind, (count, 0, 0, 0), LAT + round(north_m * DEG_PER_M),
            LON + round(east_m * lon_scale), 0.0)  # fmt: skip


def square(half_m: float, kind: int = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION) -> list:
    corners = [(-half_m, -half_m), (-half_m, half_m), (half_m, half_m), (half_m, -half_m)]
    return [vertex(n, e, 4, kind) for n, e in corners]


@pytest.fixture
def client() -> Client:
    return Client().ready()


def test_geometry() -> None:
    sq = [(0.0, 0.0), (0.0, 10.0), (10.0, 10.0), (10.0, 0.0)]
    assert inside_polygon((5.0, 5.0), sq) and not inside_polygon((15.0, 5.0), sq)
    assert self_intersects([(0.0, 0.0), (10.0, 10.0), (0.0, 10.0), (10.0, 0.0)]) and not self_intersects(sq)


@pytest.mark.parametrize(
    ("items", "error", "why"),
    [
        ([vertex(10, 0, 2), vertex(0, 10, 2)], M.MAV_MISSION_INVALID_PARAM1, "3 or more vertices"),
        ([vertex(10, 0, 3), vertex(0, 10, 3)], M.MAV_MISSION_INVALID_PARAM1, "is not followed"),
        ([(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (-5, 0, 0, 0), LAT, LON, 0.0)],
         M.MAV_MISSION_INVALID_PARAM1, "radius"),
        ([vertex(-10, -10, 4), vertex(10, 10, 4), vertex(-10, 10, 4), vertex(10, -10, 4)], M.MAV_MISSION_ERROR,
         "edges cross"),
        (square(5, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION), M.MAV_MISSION_ERROR, "keeps home out"),
        ([vertex(30, 30, 4), vertex(30, 40, 4), vertex(40, 40, 4), vertex(40, 30, 4)], M.MAV_MISSION_ERROR,
         "keeps home out"),
    ],
)  # fmt: skip
def test_a_bad_fence_is_refused_at_upload_with_the_reason(client: Client, items, error, why) -> None:
    assert upload(client, items, FENCE).type == error
    said = "".join(m.text for m in client.inbox if m.get_type() == "STATUSTEXT")  # chunks of 50 characters
    assert why in said, said


def test_a_breach_triggers_gf_action_once(client: Client) -> None:
    assert upload(client, [(M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (15, 0, 0, 0), LAT, LON,
                            0.0)], FENCE).type == M.MAV_MISSION_ACCEPTED  # fmt: skip
    v = client.vehicle
    v.arm()
    v.takeoff(5.0)
    client.run(250 * 8)
    here = v.truth_local()
    v.set_velocity_ned(3.0, 0.0, 0.0, down_m=here[2])  # the first setpoint switches to OFFBOARD
    north = TrajectorySetpoint((math.nan, math.nan, here[2]), (3.0, 0.0, 0.0))
    for _ in range(250 * 15):  # north at 3 m/s, streamed on (a reposition across the fence is not flown, as PX4's)
        v.autopilot.set_offboard(north)
        client.run()
    texts = [m.text for m in client.inbox if m.get_type() == "STATUSTEXT"]
    assert sum("Geofence violated" in t for t in texts) == 1, texts
    assert events(client).count("Failsafe activated: Autopilot disengaged, switching to hold") == 1
    assert v.mode is FlightMode.AUTO_LOITER  # GF_ACTION 2: hold
    north = v.truth_local()[0] - here[0]
    assert 14.0 < north < 20.0, f"held at {north:.1f} m north, the fence is at 15 m"


def test_mavsdk_uploads_a_geofence_and_a_flight_across_it_holds(tmp_path: Path) -> None:
    from mavsdk.plugins.geofence import FenceType, Geofence, GeofenceData, Point, Polygon
    from mavsdk.plugins.offboard import VelocityNedYaw

    from tests.interop.test_mavsdk import Drone, offset, wait

    with fleet_process(tmp_path, "--first-instance", "80", "--speed", "4", speed=4.0):
        drone = Drone(14620)  # instance 80's API link
        try:
            wait(drone.telemetry.health_all_ok, 30, "health")
            home = drone.telemetry.position()
            corners = [offset(home.latitude_deg, home.longitude_deg, n, e) for n, e in
                       ((-20, -20), (-20, 20), (20, 20), (20, -20))]  # fmt: skip
            fence = GeofenceData([Polygon([Point(lat, lon) for lat, lon in corners], FenceType.INCLUSION)], [])
            Geofence(drone.system).upload_geofence(fence)
            drone.action.arm()
            drone.action.set_takeoff_altitude(5.0)
            drone.action.takeoff()
            wait(lambda: drone.telemetry.position().relative_altitude_m > 4.0, 30, "takeoff")
            # north at 3 m/s in OFFBOARD, as a script does it (a goto across the fence is not flown, as PX4's)
            drone.offboard.set_velocity_ned(VelocityNedYaw(3.0, 0.0, 0.0, 0.0))
            drone.offboard.start()

            def north_m() -> float:
                return (drone.telemetry.position().latitude_deg - home.latitude_deg) * 111_320.0

            def stopped_past_15_m() -> bool:  # the fence is at 20 m; unfenced, it would fly on north
                v = drone.telemetry.position_velocity_ned().velocity
                return north_m() > 15.0 and math.hypot(v.north_m_s, v.east_m_s) < 0.2

            wait(stopped_past_15_m, 40 / 4, "the vehicle stopped past 15 m north")
            time.sleep(1.0)  # a second more at the 4x speed: still there
            north = north_m()
            assert 18.0 < north < 26.0, f"at {north:.1f} m north: the 20 m fence did not stop it"
        finally:
            drone.close()
