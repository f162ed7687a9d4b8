"""A simulated vehicle with its MAVLink endpoint: SimVehicle + MavlinkEndpoint on given links."""

from __future__ import annotations

from autopilot.mavlink import Link, MavlinkEndpoint
from tools.sim_vehicle import SimVehicle


class MavlinkVehicle:
    """Steps the physics and autopilot, then lets the endpoint read and answer its links."""

    def __init__(self, vehicle: SimVehicle, sysid: int, links: list[Link], on_frame=None) -> None:  # noqa: ANN001
        self.vehicle = vehicle
        self.endpoint = MavlinkEndpoint(vehicle.autopilot, sysid, links, truth=vehicle.sim.truth, on_frame=on_frame)
        self.endpoint.update(vehicle.sim.time_us)

    @property
    def sysid(self) -> int:
        return self.endpoint.sysid

    def tick(self) -> None:
        self.vehicle.tick()
        self.endpoint.update(self.vehicle.sim.time_us)

    def close(self) -> None:
        for link in self.endpoint.links:
            link.close()
