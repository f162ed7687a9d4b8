"""How a live fleet builds each instance's vehicle: its links, the folder of what it keeps, our autopilot's vehicle
(MavlinkVehicle) or a simulator port's (HilVehicle)."""

from __future__ import annotations

import os
from pathlib import Path

from mavfleet.autopilot.mavlink import Link, TcpServerLink, UdpLink
from mavfleet.autopilot.mavlink.links import LinkError
from mavfleet.autopilot.mavlink.signing import SigningStore
from mavfleet.autopilot.mavlink.stream_sets import StreamMode, default_rates
from mavfleet.sitl.ardupilot_json import ArduPilotJsonVehicle
from mavfleet.sitl.fleet_config import FleetConfig
from mavfleet.sitl.hil import HilConfig, HilVehicle
from mavfleet.sitl.link_faults import ImpairedLink
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle
from mavfleet.sitl.vehicle import CommandRefused

LINK_SEED_STRIDE = 7919  # link k of a vehicle draws its losses from the vehicle's seed + 7919 (k + 1)


def open_links(cfg: FleetConfig, instance: int) -> list[Link]:
    """The instance's links; a port in use raises LinkError naming it (and closes the others)."""
    links: list[Link] = []
    try:
        api_local, api_remote = cfg.api_ports(instance)
        coalesce = not cfg.frame_per_datagram
        api = UdpLink((cfg.host, api_local), (cfg.host, api_remote), name="api", coalesce=coalesce)
        api.streams = default_rates(StreamMode.ONBOARD)  # as PX4 SITL's API/offboard link (px4-rc.mavlink)
        links.append(api)
        gcs_local, gcs_remote = cfg.gcs_ports(instance)
        gcs = UdpLink((cfg.host, gcs_local), (cfg.host, gcs_remote), name="gcs", follow_sender=True, coalesce=coalesce)
        gcs.streams = default_rates(StreamMode.NORMAL, sitl_gcs=True)
        links.append(gcs)
        if cfg.tcp_base is not None:
            links.append(TcpServerLink((cfg.host, cfg.tcp_base + instance), name="tcp"))
    except LinkError:
        for link in links:
            link.close()
        raise
    return links


def state_dir(cfg: FleetConfig, instance: int) -> Path:
    """An instance's own folder for what persists across restarts, as PX4 SITL's rootfs/<instance>."""
    base = (
        Path(cfg.state_dir) if cfg.state_dir else Path(os.environ.get("XDG_STATE_HOME", Path.home() / ".local/state"))
    )
    return (base if cfg.state_dir else base / "mavfleet") / f"instance{instance}"


def signing_store(cfg: FleetConfig, instance: int) -> SigningStore:
    """Where the instance keeps a signing key SETUP_SIGNING gave it, as PX4 keeps its mavlink/mavlink-key."""
    return SigningStore(state_dir(cfg, instance) / "mavlink-signing-key.bin")


def signing_source(cfg: FleetConfig, instance: int) -> str | None:
    """Where the instance's signing key comes from: "--signing-key", "saved" (a key an earlier SETUP_SIGNING left in
    its state folder, which it keeps requiring), or None: it flies unsigned."""
    if cfg.signing_key is not None:
        return "--signing-key"
    return "saved" if signing_store(cfg, instance).load() is not None else None


def build_hil_vehicle(cfg: FleetConfig, instance: int, on_event=None, record=None) -> HilVehicle | ArduPilotJsonVehicle:
    """A vehicle for an external flight controller: physics and sensors on the instance's simulator port (PX4's
    protocol or Table 1's, sitl.hil; ArduPilot's JSON interface, sitl.ardupilot_json)."""
    sim = cfg.setup(instance).physics(cfg.vehicle_home(instance), cfg.vehicle_seed(instance))
    port = cfg.hil_port(instance)
    if cfg.hil == "ardupilot":
        return ArduPilotJsonVehicle(sim, cfg.sysid(instance), (cfg.host, port), HilConfig(cfg.hil_timeout_s),
                                    on_event=on_event, record=record)  # fmt: skip
    link = TcpServerLink((cfg.host, port), name="hil")
    return HilVehicle(sim, cfg.sysid(instance), link, HilConfig(cfg.hil_timeout_s), on_event=on_event,
                      protocol=cfg.hil, record=record)  # fmt: skip


def build_vehicle(cfg: FleetConfig, instance: int, record=None) -> MavlinkVehicle:
    """Our autopilot's vehicle behind its MAVLink endpoint on the instance's links."""
    seed = cfg.vehicle_seed(instance)
    # each vehicle's 50 Hz loop on its own tick: a worker's ticks then cost the same, not 5x every fifth
    sim = cfg.setup(instance).build(cfg.vehicle_home(instance), seed, cfg.params or None, outer_loop_phase=instance)
    store = signing_store(cfg, instance)
    links = open_links(cfg, instance)
    if cfg.link_faults is not None and cfg.link_faults.active:
        links = [ImpairedLink(link, cfg.link_faults, seed + LINK_SEED_STRIDE * (k + 1), _sim_clock(sim))
                 for k, link in enumerate(links)]  # fmt: skip
    return MavlinkVehicle(sim, cfg.sysid(instance), links, record=record, signing_store=store,
                          signing_key=cfg.signing_key, strict_handlers=cfg.strict_handlers)  # fmt: skip


def _sim_clock(sim):
    return lambda: sim.sim.time_us


def take_off_when_ready(v: MavlinkVehicle | HilVehicle | ArduPilotJsonVehicle, height_m: float) -> None:
    """Arm and take off once the vehicle allows it (its estimator converged); a flying one is left alone."""
    if not isinstance(v, MavlinkVehicle):
        return  # a simulator port's controller decides
    sim = v.vehicle
    if sim.armed:
        return
    try:
        sim.arm()
        sim.takeoff(height_m)
    except CommandRefused:
        pass  # not ready yet: asked again in a second
