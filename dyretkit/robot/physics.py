"""The MuJoCo robot as a servo target: set position targets, advance time, read joints and body.

The loopback bus and the CAN firmware emulator both stand the simulated robot behind a bus with this
class, so both see exactly the same physics as the evaluator (same model, same actuators).
"""

from __future__ import annotations

import mujoco
import numpy as np

from dyretkit.robot.build import build_model
from dyretkit.robot.fall import MIN_HEIGHT_M, TILT_LIMIT_RAD, fallen
from dyretkit.robot.state import BodyState, ImuSample, JointState


class SimRobot:
    """Actuators and joints are in canonical order (the MJCF lists them so; checked in tests)."""

    def __init__(self, model: mujoco.MjModel | None = None, femur_mm: float = 0.0, tibia_mm: float = 0.0):
        self.model = model if model is not None else build_model(femur_mm, tibia_mm)
        self.data = mujoco.MjData(self.model)
        self._lo = self.model.actuator_ctrlrange[:, 0].copy()
        self._hi = self.model.actuator_ctrlrange[:, 1].copy()
        # the knee sites the evaluator's fall rule reads (a knee on the ground is a fall)
        self._knees = np.array([i for i in range(self.model.nsite)
                                if (self.model.site(i).name or "").endswith("_knee")], dtype=np.intp)
        self._imu_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "imu")
        self.reset()

    def reset(self) -> None:
        """Back to the model's first keyframe (the rest pose), with derived quantities recomputed so a state
        read right after is consistent."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_ns(self) -> int:
        """Simulated time in integer nanoseconds, the unit every message and log carries."""
        return int(round(self.data.time * 1e9))

    @property
    def timestep(self) -> float:
        """The physics step (s): a caller stepping the robot to a control period steps in whole ones."""
        return float(self.model.opt.timestep)

    def set_targets(self, position: np.ndarray) -> None:
        """Position targets for the 12 servos; the actuator's own range is the last clamp."""
        self.data.ctrl[:] = np.clip(np.asarray(position, dtype=np.float64), self._lo, self._hi)

    def step(self, seconds: float) -> None:
        """Advance by whole physics steps (at least one)."""
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        mujoco.mj_step(self.model, self.data, nstep=n)

    def joint_state(self) -> JointState:
        """The joints as a bus reports them, in the canonical order, copies (the caller may keep them past the
        next step)."""
        d = self.data
        return JointState(
            t_ns=self.time_ns,
            position=d.qpos[7:19].copy(),
            velocity=d.qvel[6:18].copy(),
            effort=d.actuator_force.copy(),
        )

    def body_state(self) -> BodyState:
        """The chassis state as a bus reports it, angular velocity in the world frame (MuJoCo gives the body
        frame) and the knee heights, so the runtime applies the evaluator's fall rule."""
        d = self.data
        return BodyState(
            t_ns=self.time_ns,
            position=d.qpos[0:3].copy(),
            quaternion=d.qpos[3:7].copy(),
            linear_velocity=d.qvel[0:3].copy(),
            # the free joint's angular velocity is in the body frame: rotate to world
            angular_velocity=d.xmat[1].reshape(3, 3) @ d.qvel[3:6],
            knee_heights=d.site_xpos[self._knees, 2].copy(),
        )

    def imu_sample(self) -> ImuSample:
        """The IMU site's true reading, noise-free (a bus adds the sensor model). Computed from the physics'
        own derived quantities rather than MJCF sensors, so the model file, and with it the model hash every
        library is checked against, stays as it is. After `mj_step` those quantities (and `qacc`) describe
        the state at the start of the last physics step, so the reading is stamped with that time."""
        m, d = self.model, self.data
        mujoco.mj_rnePostConstraint(m, d)  # fills cacc: MuJoCo's accelerometer reads it the same way
        vel, acc = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._imu_site, vel, 1)
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, self._imu_site, acc, 1)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[self._imu_site])
        stamp = max(0.0, d.time - m.opt.timestep) if d.time > 0 else 0.0
        return ImuSample(t_ns=int(round(stamp * 1e9)), orientation=quat, angular_velocity=vel[:3].copy(),
                         linear_acceleration=acc[3:].copy())

    def fallen(self, tilt_limit: float = TILT_LIMIT_RAD, min_height: float = MIN_HEIGHT_M) -> bool:
        """The one fall rule's tilt and height tests on the true pose (as the runtime sees a body)."""
        return bool(fallen(self.data.qpos[3:7], self.data.qpos[2], None, tilt_limit_rad=tilt_limit,
                           min_height_m=min_height))
