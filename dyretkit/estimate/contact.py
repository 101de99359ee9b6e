"""Which feet are on the ground, with no foot sensors: two pieces of evidence, fused as independent odds.

- The gait's phase, as the gait itself states it: the foot the last setpoint places higher than the lowest
  commanded foot by more than a few millimetres is meant to be in the air. This reads every gait of the
  library alike (the spline's shape, not its parameters).
- The joint efforts: a foot carrying load pushes back through its leg (F = -J^-T tau, the same loads
  levelling reads). A foot in the air carries its own weight only.
Neither alone is enough: a gait's commanded lift says nothing of a foot that lands early on a slope or is
dragged, and the load of a lightly loaded stance foot in a three-legged phase overlaps a swing foot's
dynamic load (docs/estimation.md, "Contact")."""

from __future__ import annotations

import numpy as np

LOAD_N = 3.0  # a foot carrying more than this (N, of about 35 N body weight) is likely on the ground
LOAD_SCALE_N = 1.0
LIFT_M = 0.008  # a foot commanded this far above the lowest commanded foot is meant to swing
LIFT_SCALE_M = 0.003
FLOOR = 0.02  # no evidence is ever certain: probabilities stay in [FLOOR, 1 - FLOOR]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -30.0, 30.0)))


def load_probability(loads: np.ndarray) -> np.ndarray:
    """P(contact | load along the body's z), per foot."""
    return _sigmoid((np.asarray(loads) - LOAD_N) / LOAD_SCALE_N)


def phase_probability(commanded_feet_z: np.ndarray | None) -> np.ndarray | None:
    """P(contact | commanded foot height in the body frame), per foot; None without a setpoint."""
    if commanded_feet_z is None:
        return None
    lift = np.asarray(commanded_feet_z) - float(np.min(commanded_feet_z))
    return _sigmoid((LIFT_M - lift) / LIFT_SCALE_M)


def fuse(p_load: np.ndarray, p_phase: np.ndarray | None) -> np.ndarray:
    """The two as independent evidence on an even prior (their odds multiply), kept off 0 and 1."""
    a = np.clip(p_load, FLOOR, 1.0 - FLOOR)
    if p_phase is None:
        return a
    b = np.clip(p_phase, FLOOR, 1.0 - FLOOR)
    p = a * b / (a * b + (1.0 - a) * (1.0 - b))
    return np.clip(p, FLOOR, 1.0 - FLOOR)
