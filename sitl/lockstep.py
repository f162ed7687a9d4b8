"""Lockstep: SITL vehicles and their MAVLink peers in one process, on one simulation clock.

Each vehicle's endpoint and its peer (a formation daemon, a test, any MAVLink client that polls)
are the two ends of an in-memory link carrying the same MAVLink bytes as the sockets of a live
run. `step()` advances every vehicle one control period; the caller then lets its peers read and
answer, as fast as the CPU allows. Simulation time is the only clock, so a seed gives one message
stream, and `stream_sha256` is its fingerprint (every byte the peers send and receive, in order).

    fleet = LockstepFleet([LockstepVehicle(1, home, seed=1001, setup=VehicleSetup("quad_x"))])
    client = VehicleClient(fleet.peer_link(1), 1)      # any MAVLink client on a byte link
    while ...:
        now_s = fleet.step()
        client.poll(now_s)
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field

from mavfleet.autopilot.mavlink import Link, MemoryLink
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.sitl.link_faults import ImpairedLink, LinkFaults
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle, Record
from mavfleet.sitl.quadrotor import TruthState
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.vehicle_setup import VehicleSetup


@dataclass(frozen=True)
class LockstepVehicle:
    """One vehicle of a lockstep fleet: its system id, home (where it boots), noise seed and setup."""

    sysid: int
    home: GeodeticPoint
    seed: int
    setup: VehicleSetup = field(default_factory=VehicleSetup)


class StreamTap(Link):
    """A peer's end of a vehicle link that hashes every byte it passes, in order."""

    def __init__(self, link: Link, digest: hashlib._Hash) -> None:
        self.link, self.digest = link, digest
        self.name = link.name

    def receive(self) -> list[bytes]:
        data = self.link.receive()
        for d in data:
            self.digest.update(d)
        return data

    def send(self, data: bytes) -> None:
        self.digest.update(data)
        self.link.send(data)

    def close(self) -> None:
        self.link.close()


LINK_SEED_OFFSET = 7919  # a link's loss draws from its own generator, not the vehicle's noise


def _clock(sim: SimVehicle) -> Callable[[], int]:
    return lambda: sim.sim.time_us


class LockstepFleet:
    """Vehicles (physics + autopilot + endpoint) on in-memory links, stepped together on simulation time.

    With `record` set, every vehicle's frames, events and control-rate state go to record(...)
    (see mavfleet.sitl.mavlink_vehicle.write_record for an MCAP recorder).
    """

    def __init__(
        self,
        vehicles: list[LockstepVehicle],
        record: Callable[[Record], None] | None = None,
        link_faults: LinkFaults | None = None,
    ) -> None:
        """`link_faults` loses and delays the frames of every vehicle's link, seeded by its noise seed."""
        if not vehicles:
            raise ValueError("a lockstep fleet needs at least one vehicle")
        self._digest = hashlib.sha256()
        self.vehicles: list[MavlinkVehicle] = []
        self._peers: dict[int, StreamTap] = {}
        for spec in vehicles:
            sim = spec.setup.build(spec.home, spec.seed)
            vehicle_end, peer_end = MemoryLink.pair("api", "daemon")
            link: Link = vehicle_end
            if link_faults is not None and link_faults.active:
                link = ImpairedLink(vehicle_end, link_faults, spec.seed + LINK_SEED_OFFSET, _clock(sim))
            self.vehicles.append(MavlinkVehicle(sim, spec.sysid, [link], record=record))
            self._peers[spec.sysid] = StreamTap(peer_end, self._digest)
        self._by_sysid = {v.sysid: v for v in self.vehicles}

    def peer_link(self, sysid: int) -> Link:
        """The other end of vehicle sysid's link, for the client that talks to it."""
        return self._peers[sysid]

    def step(self) -> float:
        """Advance every vehicle one control period; returns the simulation time, s."""
        for v in self.vehicles:
            v.tick()
        return self.time_s

    @property
    def time_us(self) -> int:
        """Simulation time, integer microseconds since boot (every vehicle's clock)."""
        return self.vehicles[0].vehicle.sim.time_us

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    def truth(self, sysid: int) -> TruthState:
        return self._by_sysid[sysid].vehicle.sim.truth()

    def vehicle(self, sysid: int) -> SimVehicle:
        """The vehicle's physics and flight software (its estimate, parameters, trace)."""
        return self._by_sysid[sysid].vehicle

    @property
    def stream_sha256(self) -> str:
        """SHA-256 of every frame the peers sent and received so far, in order: the run's message stream."""
        return self._digest.hexdigest()

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
