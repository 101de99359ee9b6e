"""The robot in 3D for Rerun, from the MuJoCo model itself (Rerun has no MJCF importer).

Each body gets an entity `world/robot/<body>` whose Transform3D is the body's world pose per tick; its geoms
are static children in the body frame. Poses come from MuJoCo forward kinematics of (base pose, measured
joints), so a log that has no base pose (the real robot's) still shows the legs moving, on a base held at the
rest keyframe's height.
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

from dyretkit.robot import load_meta

ROBOT = "world/robot"
FLOOR_HALF_SIZE = 3.0  # m, the drawn part of MuJoCo's infinite plane


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _rgba(rgba: np.ndarray) -> list[int]:
    return [int(round(c * 255)) for c in np.clip(rgba, 0.0, 1.0)]


class RobotPoser:
    """Forward kinematics of one model: (joints, base pose) -> world pose of every body."""

    def __init__(self, model: mujoco.MjModel, joint_names: tuple[str, ...] | None = None):
        self.model = model
        self.data = mujoco.MjData(model)
        joint_names = joint_names or load_meta().joints
        self.qadr = np.array([model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]
                              for j in joint_names])
        self.qpos0 = (model.key_qpos[0] if model.nkey else model.qpos0).copy()
        free = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
        self.free_adr = int(model.jnt_qposadr[free[0]]) if free else None
        self.bodies = [(b, self.body_name(b)) for b in range(1, model.nbody)]

    def body_name(self, b: int) -> str:
        """A body's name in the model, or `bodyN` for an unnamed one: entity paths need a name for every
        body."""
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    def pose(self, joints: np.ndarray, base_pos: np.ndarray | None = None,
             base_quat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """joints (N, 12); base (N, 3) and (N, 4) w x y z, or None for the rest pose's base.
        Returns world positions (N, B, 3) and quaternions (N, B, 4) x y z w for the bodies in `self.bodies`."""
        if (base_pos is None) != (base_quat is None):
            raise ValueError("the base pose is a position and a quaternion: both or neither")
        m, d = self.model, self.data
        n = len(joints)
        ids = np.array([b for b, _ in self.bodies])
        pos = np.empty((n, len(ids), 3))
        quat = np.empty((n, len(ids), 4))
        for i in range(n):
            d.qpos[:] = self.qpos0
            if self.free_adr is not None and base_pos is not None and base_quat is not None:
                d.qpos[self.free_adr:self.free_adr + 3] = base_pos[i]
                d.qpos[self.free_adr + 3:self.free_adr + 7] = base_quat[i]
            d.qpos[self.qadr] = joints[i]
            mujoco.mj_kinematics(m, d)
            pos[i] = d.xpos[ids]
            quat[i] = d.xquat[ids]
        return pos, _xyzw(quat)

    def log_geometry(self, rec: rr.RecordingStream) -> int:
        """Static geoms, each under its body's entity (world-body geoms under `world`). Returns how many."""
        m = self.model
        logged = 0
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            parent = f"{ROBOT}/{self.body_name(b)}" if b > 0 else "world"
            archetype = self._geom_archetype(g)
            if archetype is not None:
                rec.log(f"{parent}/{name}", archetype, static=True)
                logged += 1
        return logged

    def _geom_archetype(self, g: int) -> rr.AsComponents | None:
        m = self.model
        kind = int(m.geom_type[g])
        size = m.geom_size[g]
        pos = m.geom_pos[g]
        quat = _xyzw(m.geom_quat[g])
        color = [_rgba(m.geom_rgba[g])]
        T = mujoco.mjtGeom
        if kind == T.mjGEOM_BOX:
            return rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[quat], colors=color,
                              fill_mode="solid")
        if kind == T.mjGEOM_SPHERE:
            return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=[pos], colors=color, fill_mode="solid")
        if kind == T.mjGEOM_ELLIPSOID:
            return rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=[quat], colors=color,
                                   fill_mode="solid")
        if kind == T.mjGEOM_CAPSULE:
            # MuJoCo: centred, half-length size[1] along local z. Rerun: from the origin to +z `length`.
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, m.geom_quat[g])
            start = pos - rot.reshape(3, 3) @ np.array([0.0, 0.0, size[1]])
            return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start],
                                 quaternions=[quat], colors=color)
        if kind == T.mjGEOM_CYLINDER:
            return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=[quat],
                                  colors=color)
        if kind == T.mjGEOM_PLANE:
            half = [size[0] or FLOOR_HALF_SIZE, size[1] or FLOOR_HALF_SIZE, 0.0005]
            return rr.Boxes3D(half_sizes=[half], centers=[pos - [0, 0, 0.0005]], quaternions=[quat],
                              colors=color, fill_mode="solid")
        return None  # meshes, height fields: not in the DyRET model
