"""The daemon against live vehicles: MAVLink over UDP/TCP/serial, paced by the wall clock.

    mavfleet formation formation/scenarios/paper.toml                 # every agent, vehicles on 14540+i
    mavfleet formation paper.toml --agents 2 --vehicles udpin://0.0.0.0:14541   # one agent per process

With --agents, this process flies only those vehicles and exchanges plans with the agents of
other processes over UDP (`formation.plans.UdpPlanBus`, port plan_port + vehicle id).
"""

from __future__ import annotations

import contextlib
import select
import signal
import time
from collections.abc import Callable

from mavfleet.formation.daemon import CONNECT_TIMEOUT_S, FormationDaemon, FormationError, TickRecord
from mavfleet.formation.plans import LocalPlanBus, UdpPlanBus
from mavfleet.formation.spec import FormationSpec
from mavfleet.formation.vehicle_client import MavutilLink, VehicleClient

# the daemon waits on its links until something arrives (its agents tick on telemetry and plans), at most this long,
# so its retries and timeouts run even when nothing does; it never spins on empty sockets
IDLE_WAIT_S = 0.02


def open_clients(
    spec: FormationSpec,
    agents: list[int],
    urls: list[str] | None,
    signing_key: bytes | None = None,
    first_instance: int = 0,
) -> dict[int, VehicleClient]:
    """One client per vehicle flown here; urls (in the order of `agents`) override the vehicles' own. Vehicle k
    is the fleet's instance first_instance + k - 1 (logs.ports.vehicle_instance): its sysid, and its default URL."""
    if urls is not None and len(urls) != len(agents):
        raise FormationError(f"urls: {len(urls)} URLs for {len(agents)} agents ({agents})")
    clients = {}
    for k, vid in enumerate(agents):
        vehicle = spec.vehicle(vid)
        sysid = vehicle.sysid(first_instance)
        if not 1 <= sysid <= 254:
            raise FormationError(f"--first-instance {first_instance}: vehicle {vid} would be sysid {sysid}, "
                                 "outside MAVLink's 1..254")  # fmt: skip
        url = urls[k] if urls is not None else vehicle.connection_url(first_instance)
        try:
            clients[vid] = VehicleClient(MavutilLink(url), sysid, url=url, signing_key=signing_key)
        except OSError as exc:
            raise FormationError(f"vehicle {vid} ({url}): cannot open: {exc}") from None
    return clients


def run_live(
    spec: FormationSpec,
    agents: list[int] | None = None,
    urls: list[str] | None = None,
    plan_port: int = 14900,
    record: Callable[[TickRecord], None] | None = None,
    log: Callable[[str], None] = print,
    signing_key: bytes | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
    event: Callable[[int, int, int, str], None] | None = None,
    first_instance: int = 0,
) -> FormationDaemon:
    """Fly the formation's agents `agents` (all by default) until they are landed and disarmed; connect_timeout_s
    and event: FormationDaemon's (the wall clock paces the run: a law that overruns its period is stopped);
    first_instance: the fleet's --first-instance (open_clients)."""
    everyone = [v.id for v in spec.vehicles]
    agents = agents or everyone
    for a in agents:
        if a not in everyone:
            raise FormationError(f"agents: no vehicle {a} in the formation (ids {everyone})")
    clients = open_clients(spec, agents, urls, signing_key, first_instance)
    bus = LocalPlanBus() if set(agents) == set(everyone) else UdpPlanBus(agents, everyone, base_port=plan_port)
    daemon = FormationDaemon(
        spec, clients, bus=bus, log=log, record=record, connect_timeout_s=connect_timeout_s, event=event, live=True
    )
    stop = {"signal": None}

    def on_signal(signum, frame) -> None:
        stop["signal"] = signum

    old = signal.signal(signal.SIGINT, on_signal), signal.signal(signal.SIGTERM, on_signal)
    bus_waits = bus.filenos() if isinstance(bus, UdpPlanBus) else []
    try:
        while not daemon.poll(time.monotonic()):
            if stop["signal"] is not None:
                log("interrupted: landing every vehicle of this daemon")
                for c in clients.values():
                    c.land()
                break
            with contextlib.suppress(InterruptedError):
                links = [c.link.fileno() for c in clients.values()]  # a TCP link dialled again has a new one
                select.select([f for f in links if f is not None] + bus_waits, [], [], IDLE_WAIT_S)
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])
        bus.close()
        for c in clients.values():
            c.link.close()
    return daemon
