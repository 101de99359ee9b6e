"""Build the MuJoCo model: the MJCF in models/, with the telescopic leg segments set through MjSpec.

The extensions are fixed lengths chosen at build time (the paper's gaits do not move them). The rest
keyframe is computed here so the feet touch the ground whatever the lengths are.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path
from typing import TypeVar

import mujoco
import numpy as np

from dyretkit.errors import UserError
from dyretkit.robot.metadata import RobotMeta, load_meta

T = TypeVar("T")

FOOT_RADIUS = 0.0142
FEMUR_M = 0.177
TIBIA_M = 0.225


def model_hash(meta: RobotMeta | None = None) -> str:
    """SHA-256 over the model's files (MJCF + metadata): the identity a library is checked against."""
    meta = meta or load_meta()
    h = hashlib.sha256()
    for f in sorted({meta.mjcf, meta.mjcf.parent / "dyret.yaml"}):
        h.update(f.name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def _check_ext(meta: RobotMeta, key: str, value: float) -> None:
    lo, hi = meta.extension_limits.get(key, (0.0, 0.0))
    if not (lo <= value <= hi):
        raise UserError(f"leg extension {key}={value} outside [{lo}, {hi}] mm")


@lru_cache(maxsize=16)
def _build_cached(mjcf: str, femur_mm: float, tibia_mm: float, rest: tuple[float, ...],
                  servo_damping: tuple[tuple[str, float], ...] = ()) -> mujoco.MjModel:
    try:
        spec = mujoco.MjSpec.from_file(mjcf)
    except Exception as exc:  # mujoco raises ValueError with a long message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        raise UserError(f"{mjcf}: cannot load MJCF ({first})") from None
    femur = FEMUR_M + femur_mm / 1000.0
    tibia = TIBIA_M + tibia_mm / 1000.0

    def need(element: T | None, kind: str, name: str) -> T:
        if element is None:
            raise UserError(f"{mjcf}: the model has no {kind} '{name}' (DyRET's MJCF contract, docs/model.md)")
        return element

    # the servo's back-EMF on top of the gearbox's mechanical damping: a saturated servo's torque then falls
    # linearly with speed, to zero at its no-load speed (docs/model.md)
    for joint, b in servo_damping:
        j = need(spec.joint(joint), "joint", joint)
        damping = np.atleast_1d(np.array(j.damping, dtype=np.float64))  # mujoco 4: [linear, poly...]
        damping[0] += b
        j.damping = damping if np.ndim(j.damping) else float(damping[0])
    for leg in ("fl", "fr", "bl", "br"):
        need(spec.body(f"{leg}_tibia"), "body", f"{leg}_tibia").pos = [0.0, 0.0, -femur]
        need(spec.geom(f"{leg}_femur_link"), "geom", f"{leg}_femur_link").fromto = [0, 0, 0, 0, 0, -femur]
        need(spec.geom(f"{leg}_tibia_link"), "geom", f"{leg}_tibia_link").fromto = [0, 0, 0, 0, 0, -(tibia - 0.03)]
        need(spec.geom(f"{leg}_foot"), "geom", f"{leg}_foot").pos = [0.0, 0.0, -tibia]
    try:
        model = spec.compile()
    except Exception as exc:
        raise UserError(f"{mjcf}: does not compile ({str(exc).strip().splitlines()[0]})") from None
    if model.nu != len(rest) or model.nq != 7 + len(rest):
        raise UserError(f"{mjcf}: expected a free base, {len(rest)} hinge joints and {len(rest)} actuators")
    # Rest keyframe: joints at the rest pose, chassis high enough that the lowest foot just touches.
    data = mujoco.MjData(model)
    data.qpos[:] = 0.0
    data.qpos[3] = 1.0
    data.qpos[7:19] = rest
    mujoco.mj_kinematics(model, data)
    foot_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in ("fl", "fr", "bl", "br")]
    lowest = min(data.geom_xpos[g][2] for g in foot_ids) - FOOT_RADIUS
    spec.add_key(name="rest", qpos=np.concatenate([[0.0, 0.0, -lowest + 0.001, 1.0, 0.0, 0.0, 0.0], rest]),
                 ctrl=np.array(rest))
    return spec.compile()


def build_model(femur_mm: float = 0.0, tibia_mm: float = 0.0, meta: RobotMeta | None = None) -> mujoco.MjModel:
    """The DyRET model with the given leg extensions (mm). Cached: the same lengths give the same object."""
    meta = meta or load_meta()
    _check_ext(meta, "femur_mm", femur_mm)
    _check_ext(meta, "tibia_mm", tibia_mm)
    if not Path(meta.mjcf).is_file():
        raise UserError(f"{meta.mjcf}: model file not found")
    damping = tuple((j, float(b)) for j, b in zip(meta.joints, meta.servo_damping, strict=True) if b)
    return _build_cached(str(meta.mjcf), float(femur_mm), float(tibia_mm), tuple(meta.rest_pose.tolist()), damping)


def rest_data(model: mujoco.MjModel) -> mujoco.MjData:
    """MjData at the rest keyframe, forward kinematics done."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    return data
