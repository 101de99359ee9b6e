"""Physics differences a real DyRET meets, as data: one definition used by robust evaluation (a seeded
sample per scenario), by `dyret library robustness` (named suites) and by the loopback robot's
scenarios (`dyret run --scenario`).

A variation edits a *compiled* model's arrays and never its structure, so every varied model has the
same sizes as the nominal one: many scenarios of a batch fit one `mujoco.rollout` call (it takes one
model per initial state). What cannot be a model array (start-pose noise, control latency) is carried
here too and applied by the consumer through `perturb_state` and `delayed_times`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import mujoco
import numpy as np

from dyretkit.errors import UserError
from dyretkit.robot.metadata import RobotMeta, load_meta
from dyretkit.schema import Choice, ListOf, MapOf, Maybe, Number, Where, load, setting

# Bounds a variation may take at all (not the sampled ranges): beyond these the model stops being a DyRET.
BOUNDS: dict[str, tuple[float, float]] = {
    "friction": (0.05, 3.0),
    "mass_scale": (0.5, 2.0),
    "payload_kg": (0.0, 5.0),
    "payload_x_m": (-0.2, 0.2),
    "payload_y_m": (-0.12, 0.12),
    "servo_torque": (0.1, 1.5),
    "servo_kp": (0.1, 3.0),
    "latency_s": (0.0, 0.2),
    "slope_rad": (0.0, 0.35),
    "slope_dir_rad": (-math.pi, math.pi),
    "start_noise_rad": (0.0, 0.2),
}
PER_JOINT_BOUNDS = (0.0, 1.5)  # a servo's torque scale: 0 = limp
LEG_OFFSET_BOUNDS_MM = (-60.0, 60.0)  # lengthen (+) or shorten (-) one leg's tibia at the foot
_JOINT = Choice("joints", "joint")  # the model's joint names (Variation.from_dict passes them)


def _bound(name: str) -> Number:
    return Number(*BOUNDS[name])


@dataclass(frozen=True)
class Variation:
    """One robot-and-world condition. The defaults are the nominal model exactly (`is_nominal`)."""

    friction: float = setting(1.0, _bound("friction"))  # every contact's sliding friction x (floor and feet)
    mass_scale: float = setting(1.0, _bound("mass_scale"))  # every body's mass and inertia x (manufacturing, cabling)
    payload_kg: float = setting(0.0, _bound("payload_kg"))  # a point mass carried on the chassis ...
    payload_x_m: float = setting(0.0, _bound("payload_x_m"))  # ... at this position in the chassis frame
    payload_y_m: float = setting(0.0, _bound("payload_y_m"))
    servo_torque: float = setting(1.0, _bound("servo_torque"))  # every servo's stall torque x (supply voltage, heat, wear)
    servo_kp: float = setting(1.0, _bound("servo_kp"))  # every servo's position gain x (firmware setting, compliance)
    latency_s: float = setting(0.0, _bound("latency_s"))  # setpoints reach the servos this much later
    slope_rad: float = setting(0.0, _bound("slope_rad"))  # the floor tilted by this much ...
    slope_dir_rad: float = setting(0.0, _bound("slope_dir_rad"))  # ... downhill towards this heading (0 = the robot's forward)
    start_noise_rad: float = setting(0.0, _bound("start_noise_rad"))  # std of the joints' start angles about the rest pose
    # per servo stall torque x (a weak one)
    joint_torque: Mapping[str, float] = setting(check=Maybe(MapOf(Number(*PER_JOINT_BOUNDS), _JOINT)),
                                                factory=dict)
    # servos stuck at their rest angle, whatever they are told
    blocked: tuple[str, ...] = setting((), Maybe(ListOf(_JOINT)))
    # per leg: tibia lengthened (+)/shortened
    leg_offset_mm: Mapping[str, float] = setting(check=Maybe(MapOf(Number(*LEG_OFFSET_BOUNDS_MM), Choice("legs", "leg"))),
                                                 factory=dict)
    seed: int = setting(0, Number(0, 2 ** 63, integer=True, open_hi=True))  # draws the start-pose noise

    # -- reading and writing ------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, doc: Any, where: str | Where = "variation", meta: RobotMeta | None = None) -> Variation:
        """A variation from a user's mapping: every key known, every number finite and within BOUNDS, joint
        and leg names the model's (dyretkit.schema)."""
        meta = meta or load_meta()
        v = load(cls, doc, where, names={"joints": meta.joints, "legs": meta.legs})
        # an empty key (`blocked:`) means none; a servo named twice is blocked once
        return replace(v, blocked=tuple(sorted(set(v.blocked or ()))), joint_torque=v.joint_torque or {},
                       leg_offset_mm=v.leg_offset_mm or {})

    def to_dict(self) -> dict[str, Any]:
        """Only what differs from nominal (a readable record in configs, manifests and logs)."""
        nominal = Variation()
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v != getattr(nominal, f.name):
                out[f.name] = dict(v) if isinstance(v, Mapping) else (list(v) if isinstance(v, tuple) else v)
        return out

    @property
    def is_nominal(self) -> bool:
        """The nominal model exactly (the seed only matters when there is start noise to draw)."""
        d = self.to_dict()
        d.pop("seed", None)
        return not d

    def start_state(self, model: mujoco.MjModel, state: np.ndarray, data: mujoco.MjData | None = None) -> np.ndarray:
        """The start state under this scenario: `state` with this scenario's seeded joint noise (`data`: a
        scratch MjData of the model to reuse; allocating one costs a millisecond)."""
        return perturb_state(model, state, self.start_noise_rad, np.random.default_rng(self.seed), data=data)



def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise UserError(f"model has no {kind.name[6:].lower()} '{name}' (docs/model.md)")
    return i


def vary_model(model: mujoco.MjModel, v: Variation, meta: RobotMeta | None = None,
               data: mujoco.MjData | None = None) -> mujoco.MjModel:
    """A copy of `model` with `v` applied to its arrays (same structure: fits one rollout with the nominal).

    The servo's strength scales its whole torque-speed line (stall torque and the speed-dependent term
    both), so a weaker servo keeps its no-load speed; see docs/model.md for the servo model."""
    if v.is_nominal:
        return model
    meta = meta or load_meta()
    m = copy.deepcopy(model)
    if v.friction != 1.0:
        m.geom_friction[:, 0] *= v.friction
    if v.mass_scale != 1.0:
        m.body_mass[1:] *= v.mass_scale
        m.body_inertia[1:] *= v.mass_scale
    if v.payload_kg > 0.0:
        _add_payload(m, v.payload_kg, np.array([v.payload_x_m, v.payload_y_m, 0.0]))
    torque = np.full(m.nu, v.servo_torque)
    for j, s in v.joint_torque.items():
        torque[meta.joint_index(j)] *= s
    if np.any(torque != 1.0):
        m.actuator_forcerange[:] *= torque[:, None]
        # the speed-dependent part of the servo (back-EMF) lives on the joint's damping: scale the
        # share of it that is the motor's (servo_damping in dyret.yaml), not the gearbox's friction
        extra = np.asarray(getattr(meta, "servo_damping", np.zeros(m.nu)), dtype=np.float64)
        if extra.any():
            dof = m.jnt_dofadr[m.actuator_trnid[:, 0]]
            m.dof_damping[dof] += extra * (torque - 1.0)
    if v.servo_kp != 1.0:
        m.actuator_gainprm[:, 0] *= v.servo_kp
        m.actuator_biasprm[:, 1] *= v.servo_kp
    for j in v.blocked:
        a = meta.joint_index(j)
        rest = float(meta.rest_pose[a])
        m.actuator_ctrlrange[a] = (rest, rest)
        m.actuator_ctrllimited[a] = 1
    for leg, mm in v.leg_offset_mm.items():
        g = _id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot")
        m.geom_pos[g, 2] -= mm / 1000.0
    if v.slope_rad > 0.0:
        g = float(np.linalg.norm(model.opt.gravity))
        # downhill towards slope_dir: gravity gains a horizontal component that way
        s = math.sin(v.slope_rad)
        m.opt.gravity[:] = (g * s * math.cos(v.slope_dir_rad), g * s * math.sin(v.slope_dir_rad),
                            -g * math.cos(v.slope_rad))
    data = data if data is not None else mujoco.MjData(m)  # scratch only: any MjData of this size will do
    mujoco.mj_setConst(m, data)  # derived constants (subtree masses, inverse weights) follow the masses
    return m


def _add_payload(m: mujoco.MjModel, kg: float, at: np.ndarray) -> None:
    """A point mass fixed to the chassis: mass, centre of mass and inertia (parallel axes) of the base."""
    b = _id(m, mujoco.mjtObj.mjOBJ_BODY, "base")
    m0 = float(m.body_mass[b])
    c0 = m.body_ipos[b].copy()
    c = (m0 * c0 + kg * at) / (m0 + kg)
    # the base's inertia is diagonal in its inertial frame (a box, axis-aligned): keep it diagonal
    d0, d1 = c0 - c, at - c
    inertia = m.body_inertia[b].copy()
    for d, mass in ((d0, m0), (d1, kg)):
        inertia += mass * np.array([d[1] ** 2 + d[2] ** 2, d[0] ** 2 + d[2] ** 2, d[0] ** 2 + d[1] ** 2])
    m.body_mass[b] = m0 + kg
    m.body_ipos[b] = c
    m.body_inertia[b] = inertia


def perturb_state(model: mujoco.MjModel, state: np.ndarray, sigma: float, rng: np.random.Generator,
                  spec: mujoco.mjtState = mujoco.mjtState.mjSTATE_FULLPHYSICS,
                  data: mujoco.MjData | None = None) -> np.ndarray:
    """A copy of a full-physics state with N(0, sigma) added to the 12 joint angles (not the base)."""
    out = np.array(state, dtype=np.float64, copy=True)
    if sigma <= 0.0:
        return out
    data = data if data is not None else mujoco.MjData(model)
    mujoco.mj_setState(model, data, out, spec)
    data.qpos[7:7 + model.nu] += rng.normal(0.0, sigma, model.nu)
    mujoco.mj_getState(model, data, out, spec)
    return out


def delayed_times(t: np.ndarray, latency_s: float) -> np.ndarray:
    """The controller time whose setpoint the servos act on at time `t`: `latency_s` earlier, never
    before the start (until the first setpoint arrives the servos hold the first one). A time shift, not a
    queue, so it is the same however a rollout is split into chunks."""
    return np.maximum(np.asarray(t, dtype=np.float64) - latency_s, 0.0)
