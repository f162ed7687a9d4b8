"""State estimation: attitude from IMU and magnetometer, position and velocity from GPS, baro and IMU."""

from mavfleet.autopilot.estimator.attitude import AttitudeEstimator
from mavfleet.autopilot.estimator.estimate import Estimate
from mavfleet.autopilot.estimator.pipeline import Estimator
from mavfleet.autopilot.estimator.position import PositionEstimator

__all__ = ["AttitudeEstimator", "Estimate", "Estimator", "PositionEstimator"]
