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

import math

import numpy as np

LOAD_N = 3.0  # a foot carrying more than this (N, of about 35 N body weight) is likely on the ground
LOAD_SCALE_N = 1.0
LIFT_M = 0.008  # a foot commanded this far above the lowest commanded foot is meant to swing
LIFT_SCALE_M = 0.003
FLOOR = 0.02  # no evidence is ever certain: probabilities stay in [FLOOR, 1 - FLOOR]


_LOGIT = math.log((1.0 - FLOOR) / FLOOR)  # the evidence of one source is bounded by FLOOR


def load_logit(loads: np.ndarray) -> np.ndarray:
    """log-odds of contact given the load along the body's z, per foot, bounded."""
    return np.clip((loads - LOAD_N) * (1.0 / LOAD_SCALE_N), -_LOGIT, _LOGIT)


def phase_logit(commanded_feet_z: np.ndarray) -> np.ndarray:
    """log-odds of contact given the commanded foot height in the body frame, per foot, bounded."""
    lift = commanded_feet_z - float(commanded_feet_z.min())
    return np.clip((LIFT_M - lift) * (1.0 / LIFT_SCALE_M), -_LOGIT, _LOGIT)


def fuse(load: np.ndarray, phase: np.ndarray | None) -> np.ndarray:
    """The two as independent evidence on an even prior (their log-odds add), kept within FLOOR of 0 and 1.
    Without a setpoint (none sent yet) the load alone."""
    x = load if phase is None else np.clip(load + phase, -_LOGIT, _LOGIT)
    return 1.0 / (1.0 + np.exp(-x))
