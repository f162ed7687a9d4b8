"""The vehicle's MAVLink 2 endpoint: PX4-compatible microservices over any byte link."""

from autopilot.mavlink.endpoint import EndpointStats, MavlinkEndpoint
from autopilot.mavlink.links import Link, MemoryLink, TcpServerLink, UdpLink

__all__ = ["EndpointStats", "Link", "MavlinkEndpoint", "MemoryLink", "TcpServerLink", "UdpLink"]
