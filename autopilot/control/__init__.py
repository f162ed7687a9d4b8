"""The control cascade: position (P) -> velocity (PID) -> attitude (P) -> rate (PID) -> mixer."""

from mavfleet.autopilot.control.attitude import AttitudeController
from mavfleet.autopilot.control.hover_thrust import HoverThrustEstimator
from mavfleet.autopilot.control.mixer import Mixer, Rotor, rotors_from_params
from mavfleet.autopilot.control.position import PositionController
from mavfleet.autopilot.control.rate import RateController

__all__ = [
    "AttitudeController",
    "HoverThrustEstimator",
    "Mixer",
    "PositionController",
    "RateController",
    "Rotor",
    "rotors_from_params",
]
