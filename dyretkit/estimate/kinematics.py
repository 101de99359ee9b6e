"""The legs' geometry: where each foot and knee is in the body frame for measured joint angles, and each
foot's Jacobian. This is the robot's geometry, not its state: the estimator, levelling and the fall rule's
knee test all read it, so it is defined once, here.

The link offsets are read from the robot's MuJoCo model at start-up (so a leg extension is the model's
own), and the kinematics is then written out in closed form: every DyRET leg is an abduction hinge about
the body's x, then two pitch hinges about the leg's y (hip and knee), with no rotated bodies between. Per
tick that is a few dozen multiplications per leg in plain Python floats; a MuJoCo pass (mj_kinematics,
mj_comPos and a mj_jacGeom per foot) or numpy on 3-vectors costs ten times as much in call overhead alone.
`tests/test_estimate.py` checks it against MuJoCo's own kinematics and Jacobians at random angles; the
constructor refuses a model whose legs are not of this shape.

Vectors are in the body frame; a caller that wants world-frame vectors rotates them itself (or passes the
orientation, as levelling's loads do)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Vec = tuple[float, float, float]
# one leg at one pose: foot centre, knee, the foot Jacobian row-major (d foot_r / d q_c at 3 r + c), and the
# cosine and sine of the abduction angle (the estimator's rolling foot reads them: computed once a tick)
LegPose = tuple[Vec, Vec, tuple[float, ...], float, float]


class LegKinematics:
    """Closed-form foot and knee positions and foot Jacobians of the model's legs."""

    def __init__(self, femur_mm: float = 0.0, tibia_mm: float = 0.0, *, model: Any = None):
        """The legs of the shipped model with these extensions, or of `model` (a MuJoCo model of the robot
        with other link offsets, such as ones measured on the robot: the extensions are then its own)."""
        from dyretkit.robot.build import build_model
        from dyretkit.robot.metadata import load_meta

        self.meta = load_meta()
        self.model = build_model(femur_mm, tibia_mm) if model is None else model
        self._chains = [_chain(self.model, leg, i) for i, leg in enumerate(self.meta.legs)]
        self._flat = [_flat(c) for c in self._chains]
        # what `feet_z` reads of each leg: the hip's z, the femur origin's, the femur's and tibia's x and z
        # offsets, and the y of the leg's frame (hz, az, o2 x z, o3 x z, y)
        self._z_chains = [(c[2], c[5], c[6], c[7], c[8], c[9], c[16]) for c in self._flat]
        m = self.model
        import mujoco

        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{self.meta.legs[0]}_foot")
        # the foot is a sphere: it touches the ground one radius below its centre
        self.foot_radius = float(m.geom_size[foot, 0])

    # -- plain floats: the estimator's tick ------------------------------------------------------------
    def leg_poses(self, q: list[float]) -> list[LegPose]:
        """Per leg, (foot, knee, Jacobian, cos q0, sin q0) in the body frame, for the joint angles `q` (canonical
        order)."""
        f0, f1, f2, f3 = self._flat
        return [_leg(f0, q[0], q[1], q[2]), _leg(f1, q[3], q[4], q[5]), _leg(f2, q[6], q[7], q[8]),
                _leg(f3, q[9], q[10], q[11])]

    def feet_z(self, q: list[float]) -> list[float]:
        """Per leg, the foot centre's body-frame height for `q` (a setpoint: where the gait puts the feet)."""
        c0, c1, c2, c3 = self._z_chains
        return [_foot_z(c0, q[0], q[1], q[2]), _foot_z(c1, q[3], q[4], q[5]), _foot_z(c2, q[6], q[7], q[8]),
                _foot_z(c3, q[9], q[10], q[11])]

    # -- numpy: start-up and levelling -------------------------------------------------------------------
    def jacobians(self, joints: np.ndarray, quaternion: np.ndarray | None = None) -> list[np.ndarray]:
        """Per leg, the (3, 3) Jacobian of its foot's position by its three joints: in the body frame, or
        in the world frame when the body's `quaternion` (w x y z) is given."""
        jac = [np.array(p[2]).reshape(3, 3) for p in self.leg_poses(np.asarray(joints, float).tolist())]
        if quaternion is None:
            return jac
        R = _quat_matrix(np.asarray(quaternion, dtype=np.float64))
        return [R @ j for j in jac]

    def legs(self, joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body frame: foot centres (L, 3), knees (L, 3) and foot Jacobians (L, 3, 3)."""
        poses = self.leg_poses(np.asarray(joints, float).tolist())
        return (np.array([p[0] for p in poses]), np.array([p[1] for p in poses]),
                np.array([p[2] for p in poses]).reshape(-1, 3, 3))

    def feet(self, joints: np.ndarray) -> np.ndarray:
        """Body frame foot centres (L, 3) for `joints` (a setpoint: where the gait puts the feet)."""
        return np.array([p[0] for p in self.leg_poses(np.asarray(joints, float).tolist())])

    def loads(self, joints: np.ndarray, effort: np.ndarray, quaternion: np.ndarray | None = None) -> np.ndarray:
        """Each foot's load along z (N; world z with the `quaternion`, body z without) of a robot standing
        still or in quasi-static stance, from its leg's efforts (F = -J^-T tau)."""
        return self.loads_from(self.jacobians(joints, quaternion), effort)

    @staticmethod
    def loads_from(jacobians: list[np.ndarray] | np.ndarray, effort: np.ndarray) -> np.ndarray:
        """`loads` from Jacobians already computed (the estimator's tick computes them once)."""
        return np.array([float(-np.linalg.solve(jac.T, effort[3 * i: 3 * i + 3])[2])
                         for i, jac in enumerate(jacobians)])


def foot_load(j: tuple[float, ...], t0: float, t1: float, t2: float) -> float | None:
    """The load along z of a foot with the (row-major) Jacobian `j` and its leg's efforts: F = -J^-T tau,
    whose z is -(r0 x r1) . tau / det J for J's rows r0, r1, r2 (Cramer). None for a singular leg (a leg
    stretched straight: its load cannot be read)."""
    j0, j1, j2, j3, j4, j5, j6, j7, j8 = j  # unpacked once: cheaper than fifteen indexings
    cx = j1 * j5 - j2 * j4
    cy = j2 * j3 - j0 * j5
    cz = j0 * j4 - j1 * j3
    det = j6 * cx + j7 * cy + j8 * cz
    if det == 0.0 or not math.isfinite(det):
        return None
    return -(cx * t0 + cy * t1 + cz * t2) / det


def _foot_z(c: tuple[float, ...], q0: float, q1: float, q2: float) -> float:
    """One foot centre's body-frame height from its leg's `_z_chains` entry."""
    hz, az, o20, o22, o30, o32, y = c
    q12 = q1 + q2
    # the leg's frame after the abduction: y (a constant: `_flat`) and z of femur, tibia and foot offsets,
    # summed
    z = az + (-math.sin(q1) * o20 + math.cos(q1) * o22) + (-math.sin(q12) * o30 + math.cos(q12) * o32)
    return hz + math.sin(q0) * y + math.cos(q0) * z


def _flat(chain: tuple) -> tuple[float, ...]:
    """A leg's offsets (`_chain`) as the flat floats `_leg` unpacks at once, with the sums that do not depend
    on the joints computed here, once, in the order `_leg` would (so the same values)."""
    h, o1, o2, o3, s = chain
    by = o1[1] + o2[1]
    fy = by + o3[1]
    return (*h, *o1, o2[0], o2[2], o3[0], o3[2], s[0], s[2], fy, by + s[1], fy - o1[1], fy - by,
            o1[1] + o2[1] + o3[1])


def _leg(c: tuple[float, ...], q0: float, q1: float, q2: float) -> LegPose:
    """One leg's pose from its flat offsets (`_flat`)."""
    hx, hy, hz, ax, _ay, az, o20, o22, o30, o32, s0_, s2_, fy, ky, fya, fyb, _y = c
    c0, s0 = math.cos(q0), math.sin(q0)
    c1, s1 = math.cos(q1), math.sin(q1)
    q12 = q1 + q2
    c12, s12 = math.cos(q12), math.sin(q12)
    # in the leg's frame after the abduction (Rx(q0) applied at the end): femur origin a, tibia origin b,
    # foot f, knee k (their y do not depend on the joints: fy, ky)
    bx = ax + c1 * o20 + s1 * o22
    bz = az - s1 * o20 + c1 * o22
    fx = bx + c12 * o30 + s12 * o32
    fz = bz - s12 * o30 + c12 * o32
    kx = bx + c12 * s0_ + s12 * s2_
    kz = bz - s12 * s0_ + c12 * s2_
    f1, f2 = hy + c0 * fy - s0 * fz, hz + s0 * fy + c0 * fz
    foot = (hx + fx, f1, f2)
    knee = (hx + kx, hy + c0 * ky - s0 * kz, hz + s0 * ky + c0 * kz)
    # columns: x x (foot - hip); a1 x (foot - femur origin) and a1 x (foot - tibia origin), a1 = Rx(q0) y
    dy, dz = f1 - hy, f2 - hz
    d1x, d2x = fx - ax, fx - bx
    # (foot - femur origin) and (foot - tibia origin) in the body frame: Rx(q0) of the leg-frame difference
    za, zb = fz - az, fz - bz
    d1y, d1z = c0 * fya - s0 * za, s0 * fya + c0 * za
    d2y, d2z = c0 * fyb - s0 * zb, s0 * fyb + c0 * zb
    # (0, c0, s0) x (dx, dy, dz) = (c0 dz - s0 dy, s0 dx, -c0 dx)
    return foot, knee, (0.0, c0 * d1z - s0 * d1y, c0 * d2z - s0 * d2y,
                        -dz, s0 * d1x, s0 * d2x,
                        dy, -c0 * d1x, -c0 * d2x), c0, s0


def _chain(m, leg: str, i: int) -> tuple:
    """The leg's offsets from the model (hip in the body, femur in hip, tibia in femur, foot and knee in
    tibia), after checking the leg has the shape the closed form assumes."""
    import mujoco

    def bid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    hip, femur, tibia = bid(f"{leg}_hip"), bid(f"{leg}_femur"), bid(f"{leg}_tibia")
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
    knee = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_knee")
    axes = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
    ok = (min(hip, femur, tibia, foot, knee) >= 0 and m.body_parentid[femur] == hip
          and m.body_parentid[tibia] == femur and m.geom_bodyid[foot] == tibia and m.site_bodyid[knee] == tibia
          and m.body_parentid[hip] == 1)
    for k, b in enumerate((hip, femur, tibia)):
        j = m.body_jntadr[b]
        ok = ok and (m.body_jntnum[b] == 1 and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
                     and j == 1 + 3 * i + k and np.allclose(m.jnt_axis[j], axes[k], atol=0, rtol=0)
                     and not np.any(m.jnt_pos[j]) and np.array_equal(m.body_quat[b], [1.0, 0.0, 0.0, 0.0]))
    if not ok:
        raise ValueError(f"leg {leg}: not an x hinge then two y hinges with unrotated links; "
                         "the closed-form kinematics does not apply to this model")

    def vec(a) -> Vec:
        return float(a[0]), float(a[1]), float(a[2])

    return (vec(m.body_pos[hip]), vec(m.body_pos[femur]), vec(m.body_pos[tibia]), vec(m.geom_pos[foot]),
            vec(m.site_pos[knee]))


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a w x y z quaternion (normalised first, as MuJoCo does)."""
    w, x, y, z = (float(v) for v in q / float(np.sqrt(q @ q)))
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
