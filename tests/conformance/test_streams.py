"""Telemetry as PX4 1.15 streams it, link by link (src/modules/mavlink/mavlink_main.cpp's stream sets per mode,
ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink for SITL's links): a fleet vehicle's API link streams PX4's
onboard set, its GCS link the normal set with SITL's seven streams raised to 50 Hz; each message counted on the
wire over simulated seconds of a hover, and read back for what it says."""

from __future__ import annotations

import math
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as M

from mavfleet.autopilot.mavlink import MavlinkEndpoint, MemoryLink
from mavfleet.autopilot.mavlink.stream_sets import ONBOARD_HZ, SITL_GCS_RAISED_HZ, StreamMode, default_rates
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.fleet_vehicles import open_links
from mavfleet.sitl.vehicle import SimVehicle

WINDOW_S = 4.0


class TwoLinks:
    """A hovering vehicle with an API link and a GCS link, streams as a fleet gives them, in memory."""

    def __init__(self) -> None:
        self.vehicle = SimVehicle("quad_x", seed=3, trace=False)
        api, self.api = MemoryLink.pair("api", "api client")
        gcs, self.gcs = MemoryLink.pair("gcs", "gcs client")
        api.streams = default_rates(StreamMode.ONBOARD)
        gcs.streams = default_rates(StreamMode.NORMAL, sitl_gcs=True)
        self.ep = MavlinkEndpoint(self.vehicle.autopilot, 1, [api, gcs], strict_handlers=True)
        self.parsers = {p: M.MAVLink(None) for p in (self.api, self.gcs)}

    def run_s(self, seconds: float) -> dict[MemoryLink, list]:
        got: dict[MemoryLink, list] = {self.api: [], self.gcs: []}
        end = self.vehicle.time_s + seconds
        while self.vehicle.time_s < end:
            self.vehicle.tick()
            self.ep.update(self.vehicle.sim.time_us)
            for peer, out in got.items():
                for data in peer.receive():
                    out.extend(self.parsers[peer].parse_buffer(data) or [])
        return got


@pytest.fixture(scope="module")
def hovering() -> tuple[TwoLinks, dict]:
    v = TwoLinks()
    v.vehicle.wait_ready()
    v.vehicle.arm()
    v.vehicle.takeoff(5.0)
    v.run_s(12.0)
    return v, v.run_s(WINDOW_S)


def rates(messages: list) -> dict[str, float]:
    return {name: n / WINDOW_S for name, n in Counter(m.get_type() for m in messages).items()}


def test_the_api_link_streams_px4s_onboard_set_at_its_rates(hovering) -> None:
    _, got = hovering
    api = rates(got[hovering[0].api])
    want = {M.mavlink_map[mid].msgname: hz for mid, hz in ONBOARD_HZ.items()}
    for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "LOCAL_POSITION_NED"):
        assert want[name] >= 30  # PX4's onboard rates: ATTITUDE 100, the others 30-50 Hz
    on_change = {"GPS_GLOBAL_ORIGIN"}  # checked at 1 Hz, sent once set and when it moves (GPS_GLOBAL_ORIGIN.hpp)
    for name, hz in want.items():
        assert api.get(name, 0.0) == pytest.approx(0.0 if name in on_change else hz, rel=0.05, abs=0.3), (name, api)
    assert api["HEARTBEAT"] == pytest.approx(1.0, abs=0.3)
    assert len(api) >= 24, sorted(api)  # and GPS_GLOBAL_ORIGIN once: 25 types


def test_the_gcs_link_streams_the_normal_set_with_sitls_raised_streams(hovering) -> None:
    v, got = hovering
    gcs = rates(got[v.gcs])
    for mid in SITL_GCS_RAISED_HZ:
        assert gcs[M.mavlink_map[mid].msgname] == pytest.approx(50.0, rel=0.05), gcs
    assert gcs["SYS_STATUS"] == pytest.approx(1.0, abs=0.3) and gcs["VFR_HUD"] == pytest.approx(4.0, abs=0.3)
    for name in ("HIGHRES_IMU", "ODOMETRY", "TIMESYNC", "SYSTEM_TIME"):  # onboard only, as PX4
        assert name not in gcs, gcs


def test_the_origin_goes_out_once_set_and_again_on_request() -> None:
    v = TwoLinks()
    got = v.run_s(8.0)
    origins = [m for m in got[v.api] if m.get_type() == "GPS_GLOBAL_ORIGIN"]
    assert len(origins) == 1 and v.vehicle.autopilot.origin is not None
    enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
    v.api.send(enc.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
                                       0, 0, 0, 0, 0, 0).pack(enc))  # fmt: skip
    again = [m for m in v.run_s(0.1)[v.api] if m.get_type() == "GPS_GLOBAL_ORIGIN"]
    assert len(again) == 1 and again[0].latitude == origins[0].latitude


def test_a_fleets_links_carry_px4s_modes() -> None:
    cfg = FleetConfig(count=1, first_instance=0, api_local_base=24580, api_remote_base=24540,
                      gcs_local_base=28570, gcs_remote_port=24550)  # fmt: skip
    links = open_links(cfg, 0)
    try:
        api, gcs = links
        assert api.streams == default_rates(StreamMode.ONBOARD)
        assert gcs.streams == default_rates(StreamMode.NORMAL, sitl_gcs=True)
    finally:
        for link in links:
            link.close()


def test_what_the_new_streams_say_matches_the_vehicle(hovering) -> None:
    v, got = hovering
    api = got[v.api]
    last = {m.get_type(): m for m in api}
    ap = v.vehicle.autopilot
    imu = last["HIGHRES_IMU"]
    assert imu.zacc == pytest.approx(-9.8, abs=0.6) and imu.fields_updated & 0b111111 == 0b111111
    assert 90_000 < imu.abs_pressure < 110_000  # Pa, as PX4 fills it
    odo = last["ODOMETRY"]
    assert odo.frame_id == M.MAV_FRAME_LOCAL_NED and odo.child_frame_id == M.MAV_FRAME_BODY_FRD
    assert odo.z == pytest.approx(ap.estimate.position_ned_m[2], abs=0.2) and math.isnan(odo.pose_covariance[0])
    target = last["ATTITUDE_TARGET"]
    assert 0.2 < target.thrust < 0.8 and abs(target.q[0]) > 0.99  # hover: level, about hover thrust
    servo = last["SERVO_OUTPUT_RAW"]
    outputs = [servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw]
    assert all(300 < o < 900 for o in outputs) and servo.servo5_raw == 0
    status = last["ESTIMATOR_STATUS"]
    assert status.flags & M.ESTIMATOR_POS_HORIZ_ABS and status.flags & M.ESTIMATOR_ATTITUDE
    assert 0.0 <= status.pos_horiz_ratio < 1.0 and status.pos_horiz_accuracy > 0
    vib = last["VIBRATION"]
    assert 0 < vib.vibration_z < 0.01 and 0 < vib.vibration_y < 0.001  # m/s, rad per sample: the sensor noise
    pings = [m for m in api if m.get_type() == "PING"]
    assert all(p.target_system == 0 for p in pings) and [p.seq for p in pings] == sorted(p.seq for p in pings)
    assert all(m.tc1 == 0 for m in api if m.get_type() == "TIMESYNC")  # requests, as PX4's stream
    pressure = last["SCALED_PRESSURE"]
    assert pressure.press_abs == pytest.approx(imu.abs_pressure / 100, rel=0.01)


def test_every_compiled_frame_is_built_from_the_vehicle_of_its_tick() -> None:
    """The compiled streams read a snapshot whose setpoint, output and geodetic slots are filled only on a tick a
    message that reads them is due: through an arming, a take-off and a climb, where every setpoint and output
    changes, each compiled frame on the wire is, byte for byte, the frame built from a whole snapshot of the
    vehicle taken at its tick."""
    import copy

    import numpy as np

    from mavfleet.autopilot.mavlink import stream_packer as packer

    v = TwoLinks()
    v.vehicle.wait_ready()
    telemetry = v.ep.telemetry
    whole = copy.copy(telemetry)  # the same vehicle, a snapshot of its own
    whole._snap = np.zeros_like(telemetry._snap)
    whole._snap_bytes = memoryview(whole._snap).cast("B")
    # streams at intervals of their own, off the others' ticks, each the only reader of its slots on some ticks
    for msg_id, interval_us in ((M.MAVLINK_MSG_ID_VFR_HUD, 7_000), (M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 9_000)):
        telemetry.set_interval(v.ep.links[1], msg_id, interval_us)
    v.vehicle.arm()
    v.vehicle.takeoff(5.0)
    checked = Counter()
    for _ in range(1500):  # 6 s: spool-up, take-off, climb
        v.vehicle.tick()
        v.ep.update(v.vehicle.sim.time_us)
        whole._snapshot(True, True, True)
        for peer in (v.api, v.gcs):
            for data in peer.receive():
                for msg in v.parsers[peer].parse_buffer(data) or []:
                    kind = packer.KINDS.get(msg.get_msgId())
                    if kind is None:
                        continue
                    frame = packer.pack_one(whole._snap, v.vehicle.sim.time_us, kind, msg.get_seq(), 1, 1)
                    assert bytes(msg.get_msgbuf()) == frame, msg.get_type()
                    checked[msg.get_type()] += 1
    assert set(checked) == set(packer.COMPILED) and min(checked.values()) >= 5, checked
