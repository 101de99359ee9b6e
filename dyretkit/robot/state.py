"""What a robot reports about itself: measured joints and the body's pose. These are robot-stage types
because the simulator (`robot.physics.SimRobot`) produces them and every later stage (bus, runtime, record)
consumes them; `dyretkit.bus.base` re-exports them for code written before they moved here."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class JointState:
    """Measured joints, as the servos (or the simulator) report them."""

    t_ns: int
    position: np.ndarray  # (12,) rad
    velocity: np.ndarray  # (12,) rad/s
    effort: np.ndarray  # (12,) N*m
    temperature: np.ndarray | None = None  # (12,) degC, where the backend knows it
    fault_bits: np.ndarray | None = None  # (12,) int, per servo, where the backend knows it


@dataclass(frozen=True)
class ImuSample:
    """One reading of the body's IMU as the unit reports it (the fields of `sensor_msgs/Imu`): this, not the
    body's pose, is what the real DyRET senses (an Xsens on USB at 100 Hz, `../shared/dyret-spec.md`). The
    orientation is the unit's own filter's, so its yaw drifts; roll and pitch are held by gravity."""

    t_ns: int  # the IMU's own stamp of the reading (ns, the bus's clock)
    orientation: np.ndarray  # (4,) w x y z: base_link in the IMU's ENU frame (REP 103)
    angular_velocity: np.ndarray  # (3,) rad/s, base_link frame (a gyro)
    linear_acceleration: np.ndarray  # (3,) m/s^2, base_link frame, specific force: +9.81 on z at rest


@dataclass(frozen=True)
class PoseSample:
    """One body pose from the lab's motion capture (`geometry_msgs/PoseStamped`: Qualisys, OptiTrack), where
    a lab has it: an absolute position the robot's own sensors cannot give, fused when present."""

    t_ns: int  # the capture system's stamp (ns, the bus's clock)
    position: np.ndarray  # (3,) m, base_link's origin in the capture system's fixed frame
    orientation: np.ndarray  # (4,) w x y z, base_link in that frame


@dataclass
class BodyState:
    """The body's true pose and velocity: only a simulator knows these (the real robot has an IMU)."""

    t_ns: int
    position: np.ndarray  # (3,) m, world
    quaternion: np.ndarray  # (4,) w x y z, world
    linear_velocity: np.ndarray  # (3,) m/s, world
    angular_velocity: np.ndarray  # (3,) rad/s, world
    knee_heights: np.ndarray | None = None  # (4,) m, world z of each knee, where the backend knows it
