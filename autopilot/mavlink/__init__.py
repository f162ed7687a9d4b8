"""The vehicle's MAVLink 2 endpoint: PX4-compatible microservices over any byte link."""

from mavfleet.autopilot.mavlink.context import EndpointStats
from mavfleet.autopilot.mavlink.endpoint import MavlinkEndpoint
from mavfleet.autopilot.mavlink.links import Link, MemoryLink, TcpServerLink, UdpLink

__all__ = ["EndpointStats", "Link", "MavlinkEndpoint", "MemoryLink", "TcpServerLink", "UdpLink"]
