"""State estimation: attitude from IMU and magnetometer, position and velocity from GPS, baro and IMU."""

from autopilot.estimator.attitude import AttitudeEstimator
from autopilot.estimator.estimate import Estimate
from autopilot.estimator.pipeline import Estimator
from autopilot.estimator.position import PositionEstimator

__all__ = ["AttitudeEstimator", "Estimate", "Estimator", "PositionEstimator"]
