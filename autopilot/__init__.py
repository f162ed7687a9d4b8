"""Flight software of one vehicle: estimator, control cascade, modes and commander, parameters.

Knows nothing of any simulator: it reads sensor frames and writes rotor commands, both records of
its own hardware abstraction (mavfleet.autopilot.hal), as PX4 modules share uORB messages.
"""

from mavfleet.autopilot.autopilot import Autopilot, AutopilotFault
from mavfleet.autopilot.events import CommandResult, Event, Reply, Severity
from mavfleet.autopilot.mission import ItemKind, MissionItem
from mavfleet.autopilot.modes import FlightMode
from mavfleet.autopilot.params import PARAMS, ParameterError, ParameterStore
from mavfleet.autopilot.setpoints import AttitudeSetpoint, RateSetpoint, RotorSetpoint, TrajectorySetpoint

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
    "ParameterError",
    "ParameterStore",
    "RateSetpoint",
    "Reply",
    "RotorSetpoint",
    "Severity",
    "TrajectorySetpoint",
]
