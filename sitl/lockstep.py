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
from mavfleet.autopilot.mavlink.links import TcpServerLink
from mavfleet.autopilot.mavlink.stream_sets import StreamMode, default_rates
from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.sitl.ardupilot_json import ArduPilotJsonVehicle
from mavfleet.sitl.hil import CONTROLLER_TIMEOUT_S, HilConfig, HilVehicle
from mavfleet.sitl.link_faults import ImpairedLink, LinkFaults
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle, tick_all
from mavfleet.sitl.quadrotor import TruthState
from mavfleet.sitl.records import Record
from mavfleet.sitl.vehicle import SimVehicle
from mavfleet.sitl.vehicle_setup import VehicleSetup
from mavfleet.sitl.world import World, WorldSpec


@dataclass(frozen=True)
class LockstepVehicle:
    """One vehicle of a lockstep fleet: its system id, home (where it boots), noise seed and setup.

    hil_port: no autopilot of ours; the vehicle serves hil_protocol on this port, PX4's simulator protocol on TCP
    (mavfleet.sitl.hil) or ArduPilot's JSON interface on UDP (mavfleet.sitl.ardupilot_json), and the fleet steps it
    in lockstep with the external flight controller."""

    sysid: int
    home: GeodeticPoint
    seed: int
    setup: VehicleSetup = field(default_factory=VehicleSetup)
    hil_port: int | None = None
    hil_protocol: str = "px4"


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


HIL_CONNECT_TIMEOUT_S = 60.0  # wall seconds a simulator port waits for its flight controller


class LockstepFleet:
    """Vehicles (physics + autopilot + endpoint) on in-memory links, stepped together on simulation time.

    With `record` set, every vehicle's frames, events and control-rate state go to record(...)
    (logs.recorder.RECORD_KINDS: an McapRecorder's or a logs.recorder_process.RunRecorder's write takes them).

    A vehicle with a hil_port is flown by an external flight controller (PX4 SITL, `mavfleet
    autopilot`): each step waits for its actuator controls, as PX4's lockstep simulators do, so the
    fleet's clock stays one. Its MAVLink API is the controller's (the caller connects to it and may
    pass that link through tap() into the stream's fingerprint). A controller that never connects
    stops the run after HIL_CONNECT_TIMEOUT_S; one that goes silent is lost (mavfleet.sitl.hil) and
    its vehicle steps on with the motors cut.
    """

    def __init__(
        self,
        vehicles: list[LockstepVehicle],
        record: Callable[[Record], None] | None = None,
        link_faults: LinkFaults | None = None,
        hil_timeout_s: float = CONTROLLER_TIMEOUT_S,
        hil_connect_timeout_s: float = HIL_CONNECT_TIMEOUT_S,
        world: WorldSpec | None = None,
        strict_handlers: bool = False,
    ) -> None:
        """`link_faults` loses and delays the frames of every vehicle's link, seeded by its noise seed;
        hil_timeout_s: a silent external controller is lost after this (wall s); hil_connect_timeout_s:
        the run stops if one has not connected after this (wall s); world: actors the vehicles can touch
        (mavfleet.sitl.world), its ground where the first vehicle's JSBSim ground lies; strict_handlers: an
        exception in a vehicle's MAVLink handlers propagates (MavlinkEndpoint)."""
        self._connect_timeout_s = hil_connect_timeout_s
        if not vehicles:
            raise ValueError("a lockstep fleet needs at least one vehicle")
        self._digest = hashlib.sha256()
        self.vehicles: list[MavlinkVehicle | HilVehicle | ArduPilotJsonVehicle] = []
        self._peers: dict[int, StreamTap] = {}
        for spec in vehicles:
            if spec.hil_port is not None:
                self.vehicles.append(self._hil_vehicle(spec, record, hil_timeout_s))
                continue
            sim = spec.setup.build(spec.home, spec.seed)
            vehicle_end, peer_end = MemoryLink.pair("api", "daemon")
            vehicle_end.streams = default_rates(StreamMode.ONBOARD)  # the daemon's link, as PX4's API link
            link: Link = vehicle_end
            if link_faults is not None and link_faults.active:
                link = ImpairedLink(vehicle_end, link_faults, spec.seed + LINK_SEED_OFFSET, _clock(sim))
            self.vehicles.append(
                MavlinkVehicle(sim, spec.sysid, [link], record=record, strict_handlers=strict_handlers)
            )
            self._peers[spec.sysid] = StreamTap(peer_end, self._digest)
        self._by_sysid = {v.sysid: v for v in self.vehicles}
        self.world = World.for_fleet(world, self.vehicles, record) if world is not None else None

    @staticmethod
    def _hil_vehicle(spec: LockstepVehicle, record, timeout_s: float) -> HilVehicle | ArduPilotJsonVehicle:
        if spec.hil_protocol == "ardupilot":
            sim = spec.setup.physics(spec.home, spec.seed)
            return ArduPilotJsonVehicle(sim, spec.sysid, ("127.0.0.1", spec.hil_port), HilConfig(timeout_s),
                                        record=record)  # fmt: skip
        link = TcpServerLink(("127.0.0.1", spec.hil_port), name="hil")
        return HilVehicle(spec.setup.physics(spec.home, spec.seed), spec.sysid, link, HilConfig(timeout_s),
                          record=record, defer_samples=True)  # fmt: skip

    def peer_link(self, sysid: int) -> Link:
        """The other end of vehicle sysid's link, for the client that talks to it."""
        if sysid not in self._peers:
            raise KeyError(f"vehicle {sysid} is flown by an external controller: connect to its MAVLink API")
        return self._peers[sysid]

    def tap(self, link: Link) -> Link:
        """A link of the caller's (an external flight controller's API) whose bytes join stream_sha256."""
        return StreamTap(link, self._digest)

    def is_hil(self, sysid: int) -> bool:
        return isinstance(self._by_sysid[sysid], HilVehicle | ArduPilotJsonVehicle)

    def step(self) -> float:
        """Advance every vehicle one control period; returns the simulation time, s."""
        if self.world is not None:
            self.world.step(self.time_us)
        failed = tick_all(self.vehicles, self._step_hil)
        if failed:
            raise next(iter(failed.values()))
        return self.time_s

    def _step_hil(self, v: HilVehicle | ArduPilotJsonVehicle) -> None:
        v.step_in_lockstep(self._connect_timeout_s)

    @property
    def time_us(self) -> int:
        """Simulation time, integer microseconds since boot (every vehicle's clock)."""
        return self.vehicles[0].physics.time_us

    @property
    def time_s(self) -> float:
        return self.time_us * 1e-6

    def truth(self, sysid: int) -> TruthState:
        return self._by_sysid[sysid].physics.truth()

    def vehicle(self, sysid: int) -> SimVehicle | None:
        """The vehicle's physics and flight software (its estimate, parameters, trace); None for a vehicle
        flown by an external controller."""
        v = self._by_sysid[sysid]
        return None if isinstance(v, HilVehicle | ArduPilotJsonVehicle) else v.vehicle

    @property
    def stream_sha256(self) -> str:
        """SHA-256 of every frame the peers sent and received so far, in order: the run's message stream."""
        return self._digest.hexdigest()

    def close(self) -> None:
        for v in self.vehicles:
            v.close()
