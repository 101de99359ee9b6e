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
from collections.abc import Sequence

LOAD_N = 3.0  # a foot carrying more than this (N, of about 35 N body weight) is likely on the ground
LOAD_SCALE_N = 1.0
LIFT_M = 0.008  # a foot commanded this far above the lowest commanded foot is meant to swing
LIFT_SCALE_M = 0.003
FLOOR = 0.02  # no evidence is ever certain: probabilities stay in [FLOOR, 1 - FLOOR]


_LOGIT = math.log((1.0 - FLOOR) / FLOOR)  # the evidence of one source is bounded by FLOOR
_INV_LOAD_SCALE, _INV_LIFT_SCALE = 1.0 / LOAD_SCALE_N, 1.0 / LIFT_SCALE_M


def probabilities(loads: Sequence[float], commanded_feet_z: Sequence[float] | None) -> list[float]:
    """Per foot of DyRET's four, the probability it is on the ground. Each source's log-odds is a logistic in
    its evidence (load above LOAD_N over LOAD_SCALE_N; commanded lift below LIFT_M over LIFT_SCALE_M),
    bounded by FLOOR; the two add as independent evidence on an even prior, bounded again (the load alone
    without a setpoint). Written out in plain floats, foot by foot: four numbers a tick, where numpy's
    per-call overhead, a loop's zip and appends and each comprehension would cost more than the arithmetic
    (tests/estimate_reference.py holds the same rule in three steps, the oracle this is checked against bit
    for bit)."""
    lim = _LOGIT
    exp = math.exp
    n0, inv_n = LOAD_N, _INV_LOAD_SCALE
    v0, v1, v2, v3 = loads
    a0, a1, a2, a3 = (v0 - n0) * inv_n, (v1 - n0) * inv_n, (v2 - n0) * inv_n, (v3 - n0) * inv_n
    # each source bounded
    a0, a1 = (-lim if a0 < -lim else (lim if a0 > lim else a0)), (-lim if a1 < -lim else (lim if a1 > lim else a1))
    a2, a3 = (-lim if a2 < -lim else (lim if a2 > lim else a2)), (-lim if a3 < -lim else (lim if a3 > lim else a3))
    if commanded_feet_z is None:
        return [1.0 / (1.0 + exp(-a0)), 1.0 / (1.0 + exp(-a1)), 1.0 / (1.0 + exp(-a2)), 1.0 / (1.0 + exp(-a3))]
    z0, z1, z2, z3 = commanded_feet_z
    lowest = min(z0, z1, z2, z3)
    lift, inv_l = LIFT_M, _INV_LIFT_SCALE
    b0, b1 = (lift - (z0 - lowest)) * inv_l, (lift - (z1 - lowest)) * inv_l
    b2, b3 = (lift - (z2 - lowest)) * inv_l, (lift - (z3 - lowest)) * inv_l
    s0 = a0 + (-lim if b0 < -lim else (lim if b0 > lim else b0))
    s1 = a1 + (-lim if b1 < -lim else (lim if b1 > lim else b1))
    s2 = a2 + (-lim if b2 < -lim else (lim if b2 > lim else b2))
    s3 = a3 + (-lim if b3 < -lim else (lim if b3 > lim else b3))
    # their sum bounded
    return [1.0 / (1.0 + exp(-(-lim if s0 < -lim else (lim if s0 > lim else s0)))),
            1.0 / (1.0 + exp(-(-lim if s1 < -lim else (lim if s1 > lim else s1)))),
            1.0 / (1.0 + exp(-(-lim if s2 < -lim else (lim if s2 > lim else s2)))),
            1.0 / (1.0 + exp(-(-lim if s3 < -lim else (lim if s3 > lim else s3))))]
