"""A URDF of the compiled MuJoCo model, so viewers that know ROS (Foxglove's 3D panel, Rerun's MCAP loader,
RViz) draw the run's robot from `/robot_description` plus `/tf` without dyretkit.

Generated from the compiled `MjModel`, not from the MJCF text: the leg lengths a run was built with
(`build_model(femur_mm, tibia_mm)`) are already in the model, and so are MuJoCo's defaults (geom classes,
`fromto` capsules turned into pos/quat/size). Names are the model's: one link per body (`base`, `fl_hip`,
…), one revolute joint per hinge with the project's joint names (`fl_j0`, …), so a `JointState` of this robot
drives it as it is. Sites (`imu`, the knees) become fixed child links: frames a user may want in a viewer,
and the content of `/tf_static`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from dyretkit.errors import UserError
from dyretkit.robot.frames import BASE_LINK
from dyretkit.robot.metadata import RobotMeta, load_meta

ROBOT_NAME = "dyret"


def quat_to_rpy(wxyz: ArrayLike) -> tuple[float, float, float]:
    """URDF's fixed-axis roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a MuJoCo w x y z quaternion."""
    w, x, y, z = (float(v) for v in np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _fmt(values: Iterable[float]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _origin(parent: ET.Element, pos: Iterable[float], quat_wxyz: ArrayLike) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(pos), rpy=_fmt(quat_to_rpy(quat_wxyz)))


@dataclass(frozen=True)
class UrdfJoint:
    """One moving joint as the URDF has it; the `/tf` writer composes the same numbers per tick."""

    name: str
    parent: str
    child: str
    pos: np.ndarray  # (3,) child link origin in the parent link
    quat: np.ndarray  # (4,) w x y z, child link orientation in the parent link at q = 0
    axis: np.ndarray  # (3,) unit, in the child link frame


@dataclass(frozen=True)
class UrdfFrame:
    """A fixed child link (from a MuJoCo site)."""

    parent: str
    child: str
    pos: np.ndarray
    quat: np.ndarray  # w x y z


@dataclass(frozen=True)
class RobotDescription:
    """The robot as URDF plus the joint and frame lists, for viewers (Foxglove) that read URDF, not MJCF."""

    urdf: str
    root: str  # the link the free joint moves (the chassis): `world` -> root comes from the body pose
    joints: tuple[UrdfJoint, ...]  # in the project's joint order
    fixed: tuple[UrdfFrame, ...]


def _name(model: mujoco.MjModel, kind: int, i: int, fallback: str) -> str:
    return mujoco.mj_id2name(model, kind, i) or f"{fallback}{i}"


def _geometry(parent: ET.Element, model: mujoco.MjModel, g: int) -> bool:
    """The geom's shape in URDF terms. A capsule is a cylinder of the same length (URDF has no capsule)."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    T = mujoco.mjtGeom
    geometry = ET.SubElement(parent, "geometry")
    if kind == T.mjGEOM_BOX:
        ET.SubElement(geometry, "box", size=_fmt(2 * size))
    elif kind == T.mjGEOM_SPHERE:
        ET.SubElement(geometry, "sphere", radius=_fmt(size[:1]))
    elif kind in (T.mjGEOM_CAPSULE, T.mjGEOM_CYLINDER):
        ET.SubElement(geometry, "cylinder", radius=_fmt(size[:1]), length=_fmt([2 * size[1]]))
    elif kind == T.mjGEOM_ELLIPSOID:  # URDF has none: the bounding sphere
        ET.SubElement(geometry, "sphere", radius=_fmt([size.max()]))
    else:
        parent.remove(geometry)
        return False
    return True


def _link(robot: ET.Element, model: mujoco.MjModel, b: int, name: str, materials: dict) -> None:
    link = ET.SubElement(robot, "link", name=name)
    if model.body_mass[b] > 0:
        inertial = ET.SubElement(link, "inertial")
        _origin(inertial, model.body_ipos[b], model.body_iquat[b])
        ET.SubElement(inertial, "mass", value=_fmt([model.body_mass[b]]))
        ixx, iyy, izz = model.body_inertia[b]  # principal axes: the inertial frame is body_iquat
        ET.SubElement(inertial, "inertia", ixx=_fmt([ixx]), ixy="0", ixz="0", iyy=_fmt([iyy]), iyz="0",
                      izz=_fmt([izz]))
    for g in np.flatnonzero(model.geom_bodyid == b):
        gname = _name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g), "geom")
        rgba = tuple(round(float(c), 4) for c in model.geom_rgba[g])
        material = materials.setdefault(rgba, f"rgba_{len(materials)}")
        for tag in ("visual", "collision"):
            element = ET.SubElement(link, tag, name=gname)
            _origin(element, model.geom_pos[g], model.geom_quat[g])
            if not _geometry(element, model, int(g)):
                link.remove(element)
                continue
            if tag == "visual":
                ET.SubElement(element, "material", name=material)


def robot_description(model: mujoco.MjModel, meta: RobotMeta | None = None) -> RobotDescription:
    """The URDF of `model` and the joint/frame table it was written from (the same numbers `/tf` uses)."""
    meta = meta or load_meta()
    robot = ET.Element("robot", name=ROBOT_NAME)
    materials: dict[tuple, str] = {}
    body_names = {b: _name(model, mujoco.mjtObj.mjOBJ_BODY, b, "body") for b in range(model.nbody)}
    roots = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    if len(roots) != 1:
        raise UserError(f"URDF: expected one body under the world, found {len(roots)}")
    body_names[roots[0]] = root = BASE_LINK  # REP 105's name for the chassis; the MJCF calls it `base`
    joint_of: dict[str, UrdfJoint] = {}
    fixed: list[UrdfFrame] = []
    lower = dict(zip(meta.joints, meta.lower, strict=True))
    upper = dict(zip(meta.joints, meta.upper, strict=True))
    effort = dict(zip(meta.joints, meta.torque_limit, strict=True))
    velocity = dict(zip(meta.joints, meta.velocity_limit, strict=True))
    for b in range(1, model.nbody):
        _link(robot, model, b, body_names[b], materials)
    for b in range(1, model.nbody):
        name, parent = body_names[b], int(model.body_parentid[b])
        if parent == 0:
            continue  # the free-floating chassis: its pose is `world -> base_link` on /tf
        jnts = [j for j in range(model.njnt) if model.jnt_bodyid[j] == b]
        if len(jnts) > 1 or (jnts and model.jnt_type[jnts[0]] != mujoco.mjtJoint.mjJNT_HINGE):
            raise UserError(f"URDF: body '{name}' needs at most one hinge joint (DyRET's MJCF, docs/model.md)")
        if jnts and np.any(np.abs(model.jnt_pos[jnts[0]]) > 1e-12):
            raise UserError(f"URDF: joint of body '{name}' is not at the body origin")
        pos, quat = model.body_pos[b].copy(), model.body_quat[b].copy()
        if not jnts:
            joint = ET.SubElement(robot, "joint", name=f"{name}_fixed", type="fixed")
            ET.SubElement(joint, "parent", link=body_names[parent])
            ET.SubElement(joint, "child", link=name)
            _origin(joint, pos, quat)
            fixed.append(UrdfFrame(body_names[parent], name, pos, quat))
            continue
        jname = _name(model, mujoco.mjtObj.mjOBJ_JOINT, jnts[0], "joint")
        if jname not in lower:
            raise UserError(f"URDF: joint '{jname}' is not in models/dyret.yaml's joint list")
        axis = model.jnt_axis[jnts[0]] / np.linalg.norm(model.jnt_axis[jnts[0]])
        joint = ET.SubElement(robot, "joint", name=jname, type="revolute")
        ET.SubElement(joint, "parent", link=body_names[parent])
        ET.SubElement(joint, "child", link=name)
        _origin(joint, pos, quat)
        ET.SubElement(joint, "axis", xyz=_fmt(axis))
        ET.SubElement(joint, "limit", lower=_fmt([lower[jname]]), upper=_fmt([upper[jname]]),
                      effort=_fmt([effort[jname]]), velocity=_fmt([velocity[jname]]))
        joint_of[jname] = UrdfJoint(jname, body_names[parent], name, pos, quat, axis)
    for s in range(model.nsite):
        b, sname = int(model.site_bodyid[s]), _name(model, mujoco.mjtObj.mjOBJ_SITE, s, "site")
        if b == 0 or sname in body_names.values():
            continue
        ET.SubElement(robot, "link", name=sname)
        joint = ET.SubElement(robot, "joint", name=f"{sname}_fixed", type="fixed")
        ET.SubElement(joint, "parent", link=body_names[b])
        ET.SubElement(joint, "child", link=sname)
        _origin(joint, model.site_pos[s], model.site_quat[s])
        fixed.append(UrdfFrame(body_names[b], sname, model.site_pos[s].copy(), model.site_quat[s].copy()))
    missing = [j for j in meta.joints if j not in joint_of]
    if missing:
        raise UserError(f"URDF: the model has no hinge for joint(s) {', '.join(missing)}")
    for k, (rgba, mname) in enumerate(materials.items()):  # first: some parsers resolve names in file order
        material = ET.Element("material", name=mname)
        ET.SubElement(material, "color", rgba=_fmt(rgba))
        robot.insert(k, material)
    ET.indent(robot)
    text = '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
    return RobotDescription(text, root, tuple(joint_of[j] for j in meta.joints), tuple(fixed))


def urdf(model: mujoco.MjModel) -> str:
    """The URDF text of `model` (`dyret` robot, the run's leg lengths)."""
    return robot_description(model).urdf
