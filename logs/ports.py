"""The UDP ports a vehicle instance's links use, after PX4 SITL (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink):
one rule that the fleet (which sends there) and the formation daemon (which listens there) share (DESIGN.md,
Identity)."""

from __future__ import annotations

API_REMOTE_BASE = 14540  # instance i's API link sends to API_REMOTE_BASE + i (MAVSDK udpin://0.0.0.0:14540)
GCS_PORT = 14550  # every instance's GCS link sends here (QGroundControl, MAVProxy)
API_MOVED_REMOTE_BASE = 24540  # an API link's remote port when API_REMOTE_BASE + i would be the GCS port


def instance_sysid(instance: int) -> int:
    """The MAVLink system id of instance i's vehicle: i + 1, as PX4 SITL's (MAV_SYS_ID = px4_instance + 1)."""
    return instance + 1


def vehicle_instance(vehicle_id: int, first_instance: int = 0) -> int:
    """The instance a scenario's vehicle flies as: id - 1, shifted by a fleet's --first-instance (so vehicle 1 of
    a fleet started with --first-instance 20 is instance 20, sysid 21, on the API port 14560)."""
    return first_instance + vehicle_id - 1


def api_remote_port(
    instance: int, base: int = API_REMOTE_BASE, gcs_port: int = GCS_PORT, moved_base: int = API_MOVED_REMOTE_BASE
) -> int:
    """The port instance i's API link sends to: base + i, except where that is the GCS port.

    With the default ports, instance 10's API port would be 14550, where every vehicle's GCS link sends: a client
    listening for vehicle 11 would take every vehicle's GCS telemetry, and answer the last sender. PX4 SITL sends
    every instance from 10 on to 14549 instead; a port per vehicle is what the formation daemon's one client per
    link needs, so that one instance sends to moved_base + i (24550 for instance 10) and every other keeps base + i.
    """
    port = base + instance
    return moved_base + instance if port == gcs_port else port
