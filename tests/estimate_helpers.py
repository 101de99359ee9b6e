"""Test helpers for the estimator: an `Estimate` of a given pose, and the IMU perturbation the estimator's
tests and benchmark add themselves (white noise, a constant gyro bias) until the buses carry the sensor
model of the sensing branch. Not a noise model of the package: tests only."""

from __future__ import annotations

import dataclasses

import numpy as np

from dyretkit.estimate.estimator import Estimate, roll_pitch_yaw
from dyretkit.robot.state import ImuSample


def estimate_of(quaternion, height: float, knees=None, t_ns: int = 0, velocity=(0.0, 0.0, 0.0)) -> Estimate:
    """An Estimate with this orientation (w x y z), height and knee heights; the rest zero, valid."""
    r, p, y = roll_pitch_yaw(np.asarray(quaternion, dtype=np.float64))
    z3, z33 = np.zeros(3), np.zeros((3, 3))
    return Estimate(t_ns=t_ns, velocity=np.asarray(velocity, dtype=np.float64), velocity_cov=z33,
                    angular_velocity=z3, yaw_rate=0.0, yaw_rate_var=0.0, roll=r, pitch=p, yaw=y,
                    attitude_var=z3, height=float(height), height_var=0.0, position=np.array([0.0, 0.0, height]),
                    position_cov=z33, contacts=np.ones(4), contacts_var=np.zeros(4),
                    knee_heights=np.full(4, 0.2) if knees is None else np.asarray(knees, dtype=np.float64),
                    imu_ok=True, valid=True)


class NoisyImu:
    """White noise on the gyro and accelerometer (the Xsens driver's declared variance, 4e-4) and a constant
    gyro bias, seeded: what the estimator must cope with, applied to a noise-free sample."""

    def __init__(self, seed: int = 0, gyro_bias=(0.0, 0.0, 0.02), gyro_std: float = 0.02, accel_std: float = 0.02):
        self.rng = np.random.default_rng(seed)
        self.bias = np.asarray(gyro_bias, dtype=np.float64)
        self.gyro_std, self.accel_std = gyro_std, accel_std

    def __call__(self, s: ImuSample | None) -> ImuSample | None:
        if s is None:
            return None
        w = s.angular_velocity + self.bias + self.rng.normal(0.0, self.gyro_std, 3)
        a = s.linear_acceleration + self.rng.normal(0.0, self.accel_std, 3)
        return dataclasses.replace(s, angular_velocity=w, linear_acceleration=a)


def noisy_bus(bus, noise: NoisyImu):
    """Wrap a bus's `cycle` so its Feedback.imu passes through `noise` (the bus is otherwise unchanged)."""
    inner = bus.cycle

    def cycle(command):
        fb = inner(command)
        return dataclasses.replace(fb, imu=noise(fb.imu))

    bus.cycle = cycle
    return bus
