"""Today's state-estimator filter as it was written before the cost pass (issue 25, "Cost"), kept as the
oracle the faster `dyretkit.estimate.leg_filter.LegFilter` is checked against: the information form
written out, two batched 6x6 inversions per tick (P^-1, then (P^-1 + H^T R^-1 H)^-1). It reads the
filter's shape (H, N, NF) from the live module, so a change of the filter's noise parameters elsewhere
does not change what this checks, while a change of the production filter's formula does."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dyretkit.estimate.contact import _LOGIT, LIFT_M, LIFT_SCALE_M, LOAD_N, LOAD_SCALE_N
from dyretkit.estimate.leg_filter import NF, H, LegFilter, N

_Q_FLAT = np.array([0, 1, N, N + 1] + [(2 + i) * (N + 1) for i in range(NF)])


class ReferenceLegFilter(LegFilter):
    """`LegFilter` with predict and update (`correct`) computed as before the cost passes (its start and mocap
    `position` are the live filter's own)."""

    def predict(self, dt: float, accel, q_accel: float, q_foot) -> None:
        x = np.array(self.x)  # the live filter keeps its state in plain floats
        (p0, p1, p2), (v0, v1, v2) = x[:2].tolist()
        a0, a1, a2 = (float(v) for v in accel)
        h = 0.5 * dt * dt
        x[:2] = ((p0 + dt * v0 + h * a0, p1 + dt * v1 + h * a1, p2 + dt * v2 + h * a2),
                 (v0 + dt * a0, v1 + dt * a1, v2 + dt * a2))
        self.x = x.tolist()
        F = np.eye(N)
        F[0, 1] = dt
        P = F @ self.P @ F.T
        c = q_accel * dt * dt / 2.0
        P.reshape(2, N * N)[:, _Q_FLAT] += [q_accel * dt ** 3 / 3.0, c, c, q_accel * dt,
                                            *(float(v) * dt for v in q_foot)]
        self.P = P

    def correct(self, rel, vel, heights, w_xy, w_z) -> None:
        # the live filter's `update` hands its rows' weights (inverse variances) to `correct`, as the
        # estimator does
        rinv = np.array([[float(w) for w in w_xy] + [0.0] * NF, [float(w) for w in w_z]])
        z = np.array([*(list(r) for r in rel), *(list(v) for v in vel), *([0.0, 0.0, h] for h in heights)],
                     dtype=np.float64)
        HtR = H.T * rinv[:, None, :]
        info = HtR @ H
        g = HtR @ z
        Y = np.linalg.inv(self.P)
        b = Y @ np.array(self.x) + g
        Y += info
        P = np.linalg.inv(Y)
        xb = P @ b
        x = xb[0].copy()
        x[:, 2] = xb[1, :, 2]
        self.x = x.tolist()
        self.P = P


# -- contact: the rule of `dyretkit.estimate.contact.probabilities` in its three steps ---------------------------
def _clip(v: float) -> float:
    return -_LOGIT if v < -_LOGIT else (_LOGIT if v > _LOGIT else v)


def load_logit(loads: Sequence[float]) -> list[float]:
    """log-odds of contact given the load along the body's z, per foot, bounded."""
    return [_clip((float(v) - LOAD_N) * (1.0 / LOAD_SCALE_N)) for v in loads]


def phase_logit(commanded_feet_z: Sequence[float]) -> list[float]:
    """log-odds of contact given the commanded foot height in the body frame, per foot, bounded."""
    lowest = float(min(commanded_feet_z))
    return [_clip((LIFT_M - (float(z) - lowest)) * (1.0 / LIFT_SCALE_M)) for z in commanded_feet_z]


def fuse(load: Sequence[float], phase: Sequence[float] | None) -> list[float]:
    """The two as independent evidence on an even prior (their log-odds add), kept within FLOOR of 0 and 1;
    without a setpoint the load alone."""
    x = list(load) if phase is None else [_clip(a + b) for a, b in zip(load, phase, strict=True)]
    return [1.0 / (1.0 + math.exp(-v)) for v in x]
