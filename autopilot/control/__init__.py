"""The control cascade: position (P) -> velocity (PID) -> attitude (P) -> rate (PID) -> mixer."""

from mavfleet.autopilot.control.attitude import AttitudeController
from mavfleet.autopilot.control.mixer import Mixer, MultirotorGeometry, RotorGeometry
from mavfleet.autopilot.control.position import PositionController
from mavfleet.autopilot.control.rate import RateController

__all__ = [
    "AttitudeController",
    "Mixer",
    "MultirotorGeometry",
    "PositionController",
    "RateController",
    "RotorGeometry",
]
