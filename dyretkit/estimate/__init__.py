"""The state estimator (robot side, between the bus and the runtime): the body's velocity, yaw rate, tilt,
height, odom pose and foot contacts from joint telemetry, the IMU and optional motion capture, each with a
covariance (docs/estimation.md). Nothing here reads the simulator's truth."""

from dyretkit.estimate.estimator import Estimate, Estimator

__all__ = ["Estimate", "Estimator"]
