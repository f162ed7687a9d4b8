"""The messages a link streams by default, and how often, by the link's mode, as PX4 1.15 configures them.

PX4 gives each MAVLink instance a mode (`mavlink start -m`) and streams that mode's set
(src/modules/mavlink/mavlink_main.cpp, Mavlink::configure_streams_to_default). Its SITL starts the
API/offboard link (UDP 14580+i to 14540+i) in onboard mode and the GCS link (18570+i to 14550) in normal
mode, then raises seven of the GCS link's streams to 50 Hz and RC_CHANNELS to 20 Hz
(ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink). The tables below are PX4's, in PX4's order, less the
messages for hardware a simulated quadrotor of ours does not have (ADSB, cameras, gimbals, distance sensors,
ESCs, EFI, hygrometer, obstacle distance, optical flow, a second GPS and its satellites, RC, Remote ID, UTM),
which PX4 does not send either before their topic is published, and those whose source we do not keep
(WIND_COV, NAV_CONTROLLER_OUTPUT, POSITION_TARGET_GLOBAL_INT, TIME_ESTIMATE_TO_TARGET,
TRAJECTORY_REPRESENTATION_WAYPOINTS, LINK_NODE_STATUS, the debug values). HEARTBEAT (1 Hz, every link) and
MISSION_CURRENT come from outside the stream sets in PX4 too.

Rates are Hz; PER_SAMPLE is PX4's unlimited_rate (sent on each new sample), which for GPS_RAW_INT is the
simulated receiver's default 10 Hz.
"""

from __future__ import annotations

from enum import StrEnum

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
PER_SAMPLE = 10.0  # PX4's unlimited_rate for GPS_RAW_INT: the simulated GPS's default rate (sitl.sensors, a floor up)
ALWAYS_HZ = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0}


class StreamMode(StrEnum):
    """PX4's MAVLink modes that a vehicle of ours has links in (Mavlink::MAVLINK_MODE_*)."""

    NORMAL = "normal"  # a ground station's link
    ONBOARD = "onboard"  # a companion computer's or an API's link (MAVSDK, the formation daemon)


def _ids(rates: dict[str, float]) -> dict[int, float]:
    return {getattr(M, f"MAVLINK_MSG_ID_{name}"): hz for name, hz in rates.items()}


NORMAL_HZ = _ids({
    "ALTITUDE": 1.0,
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 10.0,
    "ATTITUDE_TARGET": 2.0,
    "BATTERY_STATUS": 0.5,
    "ESTIMATOR_STATUS": 0.5,
    "EXTENDED_SYS_STATE": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5,
    "LOCAL_POSITION_NED": 1.0,
    "PING": 0.1,
    "POSITION_TARGET_LOCAL_NED": 1.5,
    "SCALED_PRESSURE": 1.0,
    "SERVO_OUTPUT_RAW": 1.0,  # PX4's SERVO_OUTPUT_RAW_0: the first 16 outputs
    "SYS_STATUS": 1.0,
    "VFR_HUD": 4.0,
    "VIBRATION": 0.1,
})  # fmt: skip

ONBOARD_HZ = _ids({
    "TIMESYNC": 10.0,  # streams requiring low latency come first (PX4's note)
    "HIGHRES_IMU": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE": 100.0,
    "ALTITUDE": 10.0,
    "ODOMETRY": 30.0,
    "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE_TARGET": 10.0,
    "BATTERY_STATUS": 0.5,
    "ESTIMATOR_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 5.0,
    "GLOBAL_POSITION_INT": 50.0,
    "GPS_GLOBAL_ORIGIN": 1.0,
    "GPS_RAW_INT": PER_SAMPLE,
    "HOME_POSITION": 0.5,
    "PING": 1.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "SCALED_PRESSURE": 1.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "SYS_STATUS": 5.0,
    "SYSTEM_TIME": 1.0,
    "VFR_HUD": 10.0,
    "VIBRATION": 0.5,
})  # fmt: skip

# px4-rc.mavlink's `mavlink stream -r 50 ...` on the SITL GCS link (RC_CHANNELS and OPTICAL_FLOW_RAD: none here)
SITL_GCS_RAISED_HZ = _ids({
    "POSITION_TARGET_LOCAL_NED": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE_TARGET": 50.0,
    "SERVO_OUTPUT_RAW": 50.0,
})  # fmt: skip


def default_rates(mode: StreamMode, sitl_gcs: bool = False) -> dict[int, float]:
    """msg id -> Hz a link of this mode streams from boot; sitl_gcs: with PX4 SITL's raised GCS streams."""
    rates = {**ALWAYS_HZ, **(ONBOARD_HZ if mode is StreamMode.ONBOARD else NORMAL_HZ)}
    if sitl_gcs:
        rates.update(SITL_GCS_RAISED_HZ)
    return rates
