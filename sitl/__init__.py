"""Software in the loop: the simulated world and the SITL vehicle composed from it.

The world: JSBSim physics and rotors, sensors, wind, battery (SI units and NED; JSBSim's feet and
pounds stay inside this package). The vehicle: physics + the autopilot (SimVehicle), + its MAVLink
endpoint (MavlinkVehicle); a live fleet of them on sockets (mavfleet.sitl.fleet) and a lockstep
fleet on one simulation clock (mavfleet.sitl.lockstep). May import mavfleet.autopilot and
mavfleet.logs; never mavfleet.formation or mavfleet.tools.
"""

from mavfleet.logs.geodesy import GeodeticPoint
from mavfleet.sitl.airframe import Airframe, AirframeError, RotorSpec, load_airframe
from mavfleet.sitl.mavlink_vehicle import MavlinkVehicle
from mavfleet.sitl.quadrotor import QuadrotorSim, SimulationDiverged, TruthState
from mavfleet.sitl.sensors import NoiseConfig
from mavfleet.sitl.vehicle import CommandRefused, SimVehicle
from mavfleet.sitl.wind import WindConfig

__all__ = [
    "Airframe",
    "AirframeError",
    "CommandRefused",
    "GeodeticPoint",
    "MavlinkVehicle",
    "NoiseConfig",
    "QuadrotorSim",
    "RotorSpec",
    "SimVehicle",
    "SimulationDiverged",
    "TruthState",
    "WindConfig",
    "load_airframe",
]
