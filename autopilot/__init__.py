"""Flight software of one vehicle: estimator, control cascade, modes and commander, parameters.

Knows nothing of JSBSim: it sees sensor frames (sitl.interface) and writes rotor commands.
"""

from autopilot.autopilot import Autopilot, AutopilotFault
from autopilot.control import MultirotorGeometry, RotorGeometry
from autopilot.events import CommandResult, Event, Reply, Severity
from autopilot.mission import ItemKind, MissionItem
from autopilot.modes import FlightMode
from autopilot.params import PARAMS, ParameterError, ParameterStore
from autopilot.setpoints import AttitudeSetpoint, RateSetpoint, RotorSetpoint, TrajectorySetpoint

__all__ = [
    "PARAMS",
    "AttitudeSetpoint",
    "Autopilot",
    "AutopilotFault",
    "CommandResult",
    "Event",
    "FlightMode",
    "ItemKind",
    "MissionItem",
    "MultirotorGeometry",
    "ParameterError",
    "ParameterStore",
    "RateSetpoint",
    "Reply",
    "RotorGeometry",
    "RotorSetpoint",
    "Severity",
    "TrajectorySetpoint",
]
