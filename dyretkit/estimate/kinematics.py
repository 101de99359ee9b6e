"""The legs' geometry from the robot's MuJoCo model: where each foot and knee is in the body frame for
measured joint angles, and each foot's Jacobian. This is the robot's geometry (computed from the model at
start-up), not its state: the estimator, levelling and the fall rule's knee test all read it, so it is
defined once, here.

The base is put at the origin with no rotation before the model's kinematics run, so the world frame of
that scratch `MjData` *is* the body frame; a caller that wants world-frame vectors rotates them itself (or
passes the orientation, as levelling's loads do)."""

from __future__ import annotations

import numpy as np


class LegKinematics:
    """Foot and knee positions and foot Jacobians of the model at a measured pose (one scratch MjData)."""

    def __init__(self, femur_mm: float = 0.0, tibia_mm: float = 0.0):
        import mujoco

        from dyretkit.robot.build import build_model
        from dyretkit.robot.metadata import load_meta

        self.meta = load_meta()
        self.model = build_model(femur_mm, tibia_mm)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in self.meta.legs]
        self._knees = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_knee") for leg in self.meta.legs]
        # the foot is a sphere: it touches the ground one radius below its centre
        self.foot_radius = float(m.geom_size[self._feet[0], 0])
        # each leg's three joints' dofs (canonical joint order is the MJCF's, checked in tests)
        self._dofs = [m.jnt_dofadr[1 + 3 * i: 4 + 3 * i] for i in range(len(self.meta.legs))]
        self._jp = np.zeros((3, m.nv))

    def _pose(self, joints: np.ndarray, quaternion: np.ndarray | None = None) -> None:
        import mujoco

        m, d = self.model, self.data
        d.qpos[:] = m.qpos0
        d.qpos[0:3] = 0.0
        if quaternion is not None:
            d.qpos[3:7] = quaternion
        d.qpos[7:7 + len(joints)] = joints
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)

    def _foot_jacobians(self) -> list[np.ndarray]:
        import mujoco

        out = []
        for g, dofs in zip(self._feet, self._dofs, strict=True):
            self._jp[:] = 0.0
            mujoco.mj_jacGeom(self.model, self.data, self._jp, None, g)
            out.append(self._jp[:, dofs].copy())
        return out

    def jacobians(self, joints: np.ndarray, quaternion: np.ndarray | None = None) -> list[np.ndarray]:
        """Per leg, the (3, 3) Jacobian of its foot's position by its three joints: in the body frame, or
        in the world frame when the body's `quaternion` (w x y z) is given."""
        self._pose(joints, quaternion)
        return self._foot_jacobians()

    def legs(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body frame, one model pass: foot centres (L, 3), knees (L, 3) and foot Jacobians (L, 3, 3)."""
        self._pose(joints)
        d = self.data
        return (d.geom_xpos[self._feet].copy(), d.site_xpos[self._knees].copy(),
                np.stack(self._foot_jacobians()))

    def feet(self, joints: np.ndarray) -> np.ndarray:
        """Body frame foot centres (L, 3) for `joints` (a setpoint: where the gait puts the feet)."""
        import mujoco

        m, d = self.model, self.data
        d.qpos[:] = m.qpos0
        d.qpos[0:3] = 0.0
        d.qpos[7:7 + len(joints)] = joints
        mujoco.mj_kinematics(m, d)
        return d.geom_xpos[self._feet].copy()

    def loads(self, joints: np.ndarray, effort: np.ndarray, quaternion: np.ndarray | None = None) -> np.ndarray:
        """Each foot's load along z (N; world z with the `quaternion`, body z without) of a robot standing
        still or in quasi-static stance, from its leg's efforts (F = -J^-T tau)."""
        return self.loads_from(self.jacobians(joints, quaternion), effort)

    @staticmethod
    def loads_from(jacobians: list[np.ndarray] | np.ndarray, effort: np.ndarray) -> np.ndarray:
        """`loads` from Jacobians already computed (the estimator's tick computes them once)."""
        return np.array([float(-np.linalg.solve(jac.T, effort[3 * i: 3 * i + 3])[2])
                         for i, jac in enumerate(jacobians)])
