"""PX4's events that this autopilot raises, and their metadata as a ground station reads it.

An event goes out as an EVENT message that carries only an id and packed arguments; what it says comes from the
metadata, a JSON file in libevents' format (github.com/mavlink/libevents, validation/schema.json) that PX4 builds
from its sources (Tools/px4events) and serves over MAVLink FTP, named by COMPONENT_METADATA's general file.
The ids are PX4's (platforms/common/include/px4_platform_common/events.h, events::ID): the FNV-1a hash of the
event's name in the low 24 bits, the autopilot's component (1) above them. The names, messages and argument
types are those of PX4's Commander.cpp and failsafe/framework.cpp, the enums those of PX4's
src/lib/events/enums.json.
"""

from __future__ import annotations

import json
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum

from mavfleet.autopilot.arming_report import MODE_CHECKS, NAV_STATE
from mavfleet.autopilot.events import ArmDisarmReason, FailsafeAction, FailsafeCause

NAMESPACE = "px4"
COMPONENT = 1  # PX4's events component: the autopilot
COMP_METADATA_TYPE_EVENTS = 4  # common.xml COMP_METADATA_TYPE
EVENTS_PATH = "/etc/extras/all_events.json"  # where the FTP server has the events metadata
GENERAL_PATH = "/etc/extras/component_general.json"  # and the general metadata, which COMPONENT_METADATA names


def _enum(description: str, values: type[IntEnum]) -> dict:
    """An enum of ours as the metadata has it: uint8_t, each value's lower-case name and its text."""
    entries = {str(int(v)): {"name": v.name.lower(), "description": v.text} for v in values}
    return {"type": "uint8_t", "description": description, "entries": entries}


ENUMS = {
    "arm_disarm_reason_t": _enum("Reason for arming/disarming", ArmDisarmReason),
    "failsafe_action_t": _enum("failsafe action", FailsafeAction),
    "failsafe_cause_t": _enum("Cause for entering failsafe", FailsafeCause),
}
# navigation_mode_group_t: the bit of each nav_state (Report::getModeGroup), named as PX4's enums.json names them
MODE_GROUP_NAMES = {0: ("manual", "Fully manual mode (w/o any controller support)"), 1: ("altctl", "Altitude mode"),
                    2: ("posctl", "Position mode"), 3: ("mission", "Mission mode"), 4: ("loiter", "Loiter"),
                    5: ("rtl", "RTL"), 10: ("acro", "Acro"), 14: ("offboard", "Offboard"), 15: ("stab", "Stabilized"),
                    17: ("takeoff", "Takeoff"), 18: ("land", "Land")}  # fmt: skip
# health_component_t: PX4's subsystems, by bit index
HEALTH_COMPONENT_NAMES = {
    0: ("none", "None"), 1: ("absolute_pressure", "Absolute pressure"), 2: ("differential_pressure",
    "Differential pressure"), 3: ("gps", "GPS"), 4: ("optical_flow", "Optical flow"), 5: ("vision_position",
    "Vision position estimate"), 6: ("distance_sensor", "Distance sensor"), 7: ("remote_control",
    "Remote Control (RC or Joystick)"), 8: ("motors_escs", "Motors/ESCs"), 9: ("utm", "UTM"), 10: ("logging",
    "Logging"), 11: ("battery", "Battery"), 12: ("communication_links", "Communication links"),
    13: ("rate_controller", "Rate controller"), 14: ("attitude_controller", "Attitude controller"),
    15: ("position_controller", "Position controller"), 16: ("attitude_estimate", "Attitude estimate"),
    17: ("local_position_estimate", "Local position estimate"), 18: ("mission", "Mission"), 19: ("avoidance",
    "Avoidance"), 20: ("system", "System"), 21: ("camera", "Camera"), 22: ("gimbal", "Gimbal"), 23: ("payload",
    "Payload"), 24: ("global_position_estimate", "Global position estimate"), 25: ("storage", "Storage"),
    26: ("parachute", "Parachute"), 27: ("magnetometer", "Magnetometer"), 28: ("accel", "Accelerometer"),
    29: ("gyro", "Gyroscope"), 30: ("open_drone_id", "Open Drone ID system"),
}  # fmt: skip
ENUMS["navigation_mode_group_t"] = {
    "type": "uint32_t", "description": "Navigation/flight mode group bits", "is_bitfield": True,
    "entries": {str(1 << i): {"name": n, "description": d} for i, (n, d) in MODE_GROUP_NAMES.items()},
}  # fmt: skip
ENUMS["health_component_t"] = {
    "type": "uint32_t", "description": "Bitfield for subsystems & components", "is_bitfield": True,
    "entries": {str(1 << i): {"name": n, "description": d} for i, (n, d) in HEALTH_COMPONENT_NAMES.items()},
}  # fmt: skip
BASE_TYPES = {"uint8_t": "<B", "int8_t": "<b", "uint16_t": "<H", "int16_t": "<h", "uint32_t": "<I",
              "int32_t": "<i", "uint64_t": "<Q", "int64_t": "<q", "float": "<f"}  # fmt: skip


@dataclass(frozen=True)
class EventDefinition:
    """One of PX4's events: its name, message ({1} the first argument) and arguments (type, name) in order."""

    name: str
    message: str
    arguments: tuple[tuple[str, str], ...] = ()
    group: str = "default"
    kind: str = ""  # libevents' "type": "summary" for the health and arming-check summaries

    @property
    def id(self) -> int:
        return event_id(self.name)

    def pack_arguments(self, values: tuple) -> bytes:
        """The arguments as EVENT carries them: each in its type's little-endian bytes, one after the other."""
        if len(values) != len(self.arguments):
            raise ValueError(f"{self.name} takes {len(self.arguments)} arguments, got {len(values)}")
        out = b""
        for (kind, _), value in zip(self.arguments, values, strict=True):
            out += struct.pack(BASE_TYPES[ENUMS[kind]["type"] if kind in ENUMS else kind], int(value))
        return out


def event_id(name: str) -> int:
    """PX4's events::ID(name): FNV-1a (32 bit) of the name, its low 24 bits, with the component above them."""
    h = 0x811C9DC5
    for byte in name.encode():
        h = ((h ^ byte) * 0x01000193) & 0xFFFFFFFF
    return (h & 0xFFFFFF) | (COMPONENT << 24)


CHECK_ARGUMENTS = (("navigation_mode_group_t", "modes"), ("uint8_t", "health_component_index"))
HEALTH = "health_component_t"
EVENTS = {
    d.name: d
    for d in (
        EventDefinition("commander_armed_by", "Armed by {1}", (("arm_disarm_reason_t", "calling_reason"),)),
        EventDefinition("commander_disarmed_by", "Disarmed by {1}", (("arm_disarm_reason_t", "calling_reason"),)),
        EventDefinition("commander_takeoff_detected", "Takeoff detected"),
        # failsafe/framework.cpp, FailsafeBase::notifyUser (no delayed Hold); the mode is the user's intended one
        EventDefinition("commander_failsafe_enter_generic",
                        "Failsafe activated: Autopilot disengaged, switching to {2}",
                        (("uint32_t", "mavlink_mode"), ("failsafe_action_t", "failsafe_action"))),
        EventDefinition("commander_failsafe_enter_generic_warn", "Failsafe warning:", (("uint32_t", "mavlink_mode"),)),
        EventDefinition("commander_failsafe_enter", "{3}: switching to {2}",
                        (("uint32_t", "mavlink_mode"), ("failsafe_action_t", "failsafe_action"),
                         ("failsafe_cause_t", "failsafe_cause"))),
        EventDefinition("commander_failsafe_enter_warn", "Failsafe warning: {2}",
                        (("uint32_t", "mavlink_mode"), ("failsafe_cause_t", "failsafe_cause"))),
        EventDefinition("commander_failsafe_enter_low_bat", "Low battery level, return advised"),
        EventDefinition("commander_failsafe_enter_crit_bat_warn", "Critical battery level, land now"),
        EventDefinition("commander_failsafe_enter_crit_low_bat_warn", "Emergency battery level, land immediately"),
        EventDefinition("commander_landing_detected", "Landing detected"),
        # HealthAndArmingChecks/Common.cpp, Report::report: the summaries around the failing checks
        EventDefinition("commander_arming_check_summary", "Arming check summary event",
                        (("uint8_t", "chunk_idx"), (HEALTH, "error"), (HEALTH, "warning"),
                         ("navigation_mode_group_t", "can_arm"), ("navigation_mode_group_t", "can_run")),
                        group="arming_check", kind="summary"),
        EventDefinition("commander_health_summary", "Health report summary event",
                        (("uint8_t", "chunk_idx"), (HEALTH, "is_present"), (HEALTH, "error"), (HEALTH, "warning")),
                        group="health", kind="summary"),
        *(EventDefinition(name, message, CHECK_ARGUMENTS, group="arming_check")
          for name, message, _, _ in MODE_CHECKS),
    )
}  # fmt: skip


def events_json() -> bytes:
    """The events metadata file, in libevents' format (version 2)."""
    groups: dict[str, dict] = {}
    for d in EVENTS.values():
        event = {"name": d.name, "message": d.message}
        if d.arguments:
            event["arguments"] = [{"type": kind, "name": name} for kind, name in d.arguments]
        if d.kind:
            event["type"] = d.kind
        groups.setdefault(d.group, {"events": {}})["events"][str(d.id & 0xFFFFFF)] = event
    # which custom modes (HEARTBEAT) make up each mode group, for a ground station to find the current mode's
    mode_groups = {str(NAV_STATE[m]): [m.custom_mode] for m in NAV_STATE}
    component = {"namespace": NAMESPACE, "enums": ENUMS, "event_groups": groups,
                 "navigation_mode_groups": {"groups": mode_groups},
                 "supported_protocols": ["health_and_arming_check"]}  # fmt: skip
    return json.dumps({"version": 2, "components": {str(COMPONENT): component}}, indent=1).encode()


def general_json(files: dict[str, bytes]) -> bytes:
    """The general metadata file (COMP_METADATA_TYPE_GENERAL, version 1): where the events metadata is, and its
    CRC-32 (a ground station caches by it)."""
    events = {
        "type": COMP_METADATA_TYPE_EVENTS,
        "uri": mftp_uri(EVENTS_PATH),
        "fileCrc": zlib.crc32(files[EVENTS_PATH]),
    }
    return json.dumps({"version": 1, "metadataTypes": [events]}, indent=1).encode()


def metadata_files() -> dict[str, bytes]:
    """The files the vehicle's FTP server holds: the events metadata and the general file naming it."""
    files = {EVENTS_PATH: events_json()}
    files[GENERAL_PATH] = general_json(files)
    return files


def mftp_uri(path: str) -> str:
    """A file on the vehicle's FTP server as a ground station is given it ("mftp://etc/extras/...")."""
    return "mftp:/" + path


METADATA_FILES = metadata_files()  # the same for every vehicle
