"""The simulator ports an external flight controller flies one of our vehicles through: one rule per protocol.

px4 and table1 (sitl.hil): TCP 4560 + i, as PX4 SITL instance i connects (PX4's simulator_mavlink);
ardupilot (sitl.ardupilot_json): UDP 9002 + 10 i, where ArduPilot SITL instance i (`-I i`) sends its servo packets
(ArduPilot's libraries/AP_HAL_SITL/SITL_cmdline.cpp).
"""

from __future__ import annotations

from dataclasses import dataclass

from mavfleet.sitl.ardupilot_json import INSTANCE_PORT_STRIDE, JSON_PORT_BASE
from mavfleet.sitl.hil import HIL_PORT_BASE
from mavfleet.sitl.hil import PROTOCOLS as MAVLINK_PROTOCOLS


@dataclass(frozen=True, slots=True)
class PortRule:
    """transport: "tcp" or "udp"; base: instance 0's port; stride: the ports between two instances'; controller:
    how the user starts the flight controller for instance {i} on port {port}, at home {lat},{lon},{alt}."""

    transport: str
    base: int
    stride: int
    controller: str

    def port(self, instance: int, base: int | None = None) -> int:
        return (self.base if base is None else base) + self.stride * instance


_PX4 = PortRule("tcp", HIL_PORT_BASE, 1, "PX4 SITL: PX4_SIM_MODEL=none_iris ... px4 -i {i} for tcp {port}")
RULES = {
    "px4": _PX4,
    "table1": PortRule(
        "tcp", HIL_PORT_BASE, 1, "a Table 1 controller: python -m mavfleet.tools.examples.table1_square --port {port}"
    ),
    "ardupilot": PortRule(
        "udp",
        JSON_PORT_BASE,
        INSTANCE_PORT_STRIDE,
        "ArduPilot SITL: sim_vehicle.py -v ArduCopter --model JSON -I {i} -l {lat},{lon},{alt},0 for udp {port}",
    ),
}
PROTOCOLS = tuple(RULES)
assert set(MAVLINK_PROTOCOLS) <= set(PROTOCOLS)


def port_rule(protocol: str) -> PortRule:
    rule = RULES.get(protocol)
    if rule is None:
        raise ValueError(f"simulator protocol {protocol!r}: expected one of {', '.join(PROTOCOLS)}")
    return rule
