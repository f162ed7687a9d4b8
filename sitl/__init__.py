"""The simulated world: JSBSim physics, rotors, sensors, wind, clocks.

Knows nothing of MAVLink or of control. Everything public is SI and NED; JSBSim's feet and
pounds stay inside this package.
"""

from logs.geodesy import GeodeticPoint
from sitl.airframe import Airframe, AirframeError, RotorSpec, load_airframe
from sitl.quadrotor import QuadrotorSim, SimulationDiverged, TruthState
from sitl.sensors import NoiseConfig
from sitl.wind import WindConfig

__all__ = [
    "Airframe",
    "AirframeError",
    "GeodeticPoint",
    "NoiseConfig",
    "QuadrotorSim",
    "RotorSpec",
    "SimulationDiverged",
    "TruthState",
    "WindConfig",
    "load_airframe",
]
