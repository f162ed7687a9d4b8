"""The control cascade: position (P) -> velocity (PID) -> attitude (P) -> rate (PID) -> mixer."""

from autopilot.control.attitude import AttitudeController
from autopilot.control.mixer import Mixer, MultirotorGeometry, RotorGeometry
from autopilot.control.position import PositionController
from autopilot.control.rate import RateController

__all__ = [
    "AttitudeController",
    "Mixer",
    "MultirotorGeometry",
    "PositionController",
    "RateController",
    "RotorGeometry",
]
