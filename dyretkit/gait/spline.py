"""A continuous first-order (piecewise-linear) periodic curve per joint: the commanded angle.

Reconstruction of the paper's controller (docs/gait.md): with tau = frac(t / T - phase) the joint goes
linearly from offset - A to offset + A over tau in [0, duty) and back over [duty, 1). Parameters are an
array (..., 5, 12): rows amplitude, phase, duty, offset, period; columns the canonical joints. The same
function serves evaluation (a whole batch over a whole rollout at once) and the runtime (one tick).
"""

from __future__ import annotations

import math

import numpy as np

PARAMS = ("amplitude", "phase", "duty", "offset", "period")
AMPLITUDE, PHASE, DUTY, OFFSET, PERIOD = range(5)

# The paper's fixed values (Section 3.3): phase per leg as a fraction of the period, duty cycle 0.25.
LEG_PHASE = {"fl": 0.0, "fr": 0.75, "bl": 0.5, "br": 0.25}
DUTY_CYCLE = 0.25
GAIT_PERIOD_S = 1.0  # choice, docs/gait.md


def default_params(rest_pose: np.ndarray, legs: tuple[str, ...] = ("fl", "fr", "bl", "br"),
                   period: float = GAIT_PERIOD_S, duty: float = DUTY_CYCLE) -> np.ndarray:
    """The fixed part of every layout: zero amplitude, paper phases and duty, offset = rest pose."""
    p = np.zeros((5, 3 * len(legs)))
    p[PHASE] = np.repeat([LEG_PHASE[leg] for leg in legs], 3)
    p[DUTY] = duty
    p[OFFSET] = rest_pose
    p[PERIOD] = period
    return p


def setpoints(params: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Joint setpoints for params (..., 5, J) at times t (M,) or scalar -> (..., M, J) or (..., J).

    Vectorised over individuals and time; no Python loop per step. One parameter set at one time (the
    runtime's tick) takes `_one`, the same operations on plain floats.
    """
    params = np.asarray(params, dtype=np.float64)
    scalar = np.ndim(t) == 0
    if scalar and params.shape == (5, params.shape[-1]):
        try:
            return _one(params, float(t))
        except ZeroDivisionError:  # a zero period: numpy's inf/nan, from the vectorised path below
            pass
    tt = np.atleast_1d(np.asarray(t, dtype=np.float64))[:, None]  # (M, 1)
    amp = params[..., AMPLITUDE, None, :]
    phase = params[..., PHASE, None, :]
    duty = params[..., DUTY, None, :]
    off = params[..., OFFSET, None, :]
    period = params[..., PERIOD, None, :]
    tau = tt / period - phase
    tau = tau - np.floor(tau)
    rising = tau < duty
    # Guard the divisions: duty is validated to lie in (0, 1) by the layouts, but a zero here would be NaN.
    up = tau / np.where(duty > 0, duty, 1.0)
    down = (tau - duty) / np.where(duty < 1, 1.0 - duty, 1.0)
    frac = np.where(rising, up, 1.0 - down)  # 0 -> 1 while rising, 1 -> 0 while falling
    out = off + amp * (2.0 * frac - 1.0)
    return out[..., 0, :] if scalar else out


def _one(params: np.ndarray, t: float) -> np.ndarray:
    """`setpoints` of one (5, J) parameter set at one time, in plain floats: on 12 joints numpy's per-call
    overhead is most of the cost."""
    return np.array(one_of_rows(params.tolist(), t))


def one_of_rows(rows: list[list[float]], t: float) -> list[float]:
    """`_one` of the parameter rows as plain floats (`params.tolist()`: a caller that reads the period from
    the same rows converts them once). The same operations in the same order as the vectorised path, so
    the same bits (tests/test_gait.py checks them, NaN and infinite parameters included); a zero period
    raises ZeroDivisionError, where the vectorised path gives inf/nan."""
    out = []
    for amp, phase, duty, off, period in zip(*rows, strict=True):
        tau = t / period - phase
        tau = tau - (math.floor(tau) if math.isfinite(tau) else tau)  # np.floor: inf - inf and nan are nan
        if tau < duty:
            frac = tau / (duty if duty > 0 else 1.0)
        else:
            frac = 1.0 - (tau - duty) / (1.0 - duty if duty < 1 else 1.0)
        out.append(off + amp * (2.0 * frac - 1.0))
    return out


def columns(rows: list[list[float]]) -> list[tuple[float, float, float, float, float, float]] | None:
    """The parameter rows per joint, (amplitude, phase, duty, offset, period, 1 - duty), for
    `one_of_columns`: None unless every duty lies in (0, 1), where `one_of_rows`'s guards of the divisions
    both take the duty (the layouts' range). Built once per parameter set (the runtime keeps them)."""
    amp, phase, duty, off, period = rows
    if not all(0.0 < d < 1.0 for d in duty):
        return None
    return [(a, p, d, o, t, 1.0 - d) for a, p, d, o, t in zip(amp, phase, duty, off, period, strict=True)]


def one_of_columns(cols: list[tuple[float, float, float, float, float, float]], t: float) -> list[float]:
    """`one_of_rows` of `columns(rows)`: the same operations in the same order, so the same bits, without the
    guards that duties in (0, 1) make moot. A non-finite phase of the cycle (tau) raises OverflowError or
    ValueError from `math.floor` and a zero period ZeroDivisionError: the caller then takes `one_of_rows`,
    whose handling of those is numpy's (tests/test_gait.py compares the two)."""
    out: list[float] = []
    append = out.append
    floor = math.floor
    for amp, phase, duty, off, period, rest in cols:
        tau = t / period - phase
        tau = tau - floor(tau)
        append(off + amp * (2.0 * (tau / duty if tau < duty else 1.0 - (tau - duty) / rest) - 1.0))
    return out
