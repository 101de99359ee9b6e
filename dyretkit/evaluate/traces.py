"""From sampled sensor traces to fitness and descriptors (the paper's eq. 1-4).

Kept apart from the rollout so the same arithmetic runs on whatever produced the samples, and so the
result depends only on the samples, never on how the rollout was chunked or split across workers.
Sensor layout: the <sensor> block of models/dyret.xml, in its order.
"""

from __future__ import annotations

import numpy as np

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.robot.fall import wrap_angle, yaw_of  # yaw_of: its one definition, beside up_z

POS, QUAT, LINVEL, ANGMOM, KNEES = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13), slice(13, 25)
NSENSOR = 28


def fallen_mask(samples: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    """(..., S, 28) -> (..., S) bool: the one fall rule (`dyretkit.robot.fall`) with this config's limits."""
    from dyretkit.robot.fall import fallen

    return fallen(samples[..., QUAT], samples[..., 2], samples[..., KNEES][..., 2::3],
                  tilt_limit_rad=cfg.tilt_limit_rad, min_height_m=cfg.min_height_m,
                  knee_min_height_m=cfg.knee_min_height_m)


def first_fall(samples: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    """(n, S, 28) -> (n,) index of the first fallen sample, S where none fell."""
    mask = fallen_mask(samples, cfg)
    any_fall = mask.any(axis=1)
    return np.where(any_fall, mask.argmax(axis=1), mask.shape[1])


def score(samples: np.ndarray, cfg: EvalConfig, steps: np.ndarray | None = None, fall_at: np.ndarray | None = None,
          horizon: np.ndarray | None = None) -> EvalResult:
    """samples (n, S, 28) at times k / sample_hz, k = 0..S-1, with S = duration * sample_hz.

    `horizon` (n,): read only the samples before it (a robust verdict reached there: later samples of a
    dropped scenario were never simulated); a fall at or after it does not count."""
    n, S, _ = samples.shape
    dt = 1.0 / cfg.sample_hz
    fall_at = first_fall(samples, cfg) if fall_at is None else fall_at
    end = fall_at if horizon is None else np.minimum(fall_at, horizon)
    fallen = fall_at < (S if horizon is None else horizon)
    time_upright = np.where(fallen, fall_at * dt, cfg.duration_s)
    valid = np.arange(S)[None, :] < end[:, None]  # the samples before the fall
    count = valid.sum(axis=1)

    yaw = yaw_of(samples[..., QUAT])
    dyaw = wrap_angle(np.diff(yaw, axis=1))
    dvalid = valid[:, 1:]
    dcount = dvalid.sum(axis=1)
    turn_rate = np.where(dcount > 0, (dyaw / dt * dvalid).sum(axis=1) / np.maximum(dcount, 1), 0.0)

    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    v_fwd = np.einsum("nsk,nsk->ns", samples[..., LINVEL][..., :2], heading)
    speed = np.where(count > 0, (v_fwd * valid).sum(axis=1) / np.maximum(count, 1), 0.0)

    L = samples[..., ANGMOM]
    sm_s = L[..., 0] ** 2 + L[..., 1] ** 2
    sm = np.where(count > 0, (sm_s * valid).sum(axis=1) / np.maximum(count, 1), 0.0)

    c = cfg.stability_c
    stability = np.where(sm < c, c - sm, 0.0)
    fitness = np.where(fallen, time_upright, time_upright + stability)
    normalized = (fitness - time_upright) / c
    return EvalResult(
        fitness=fitness,
        normalized_fitness=normalized,
        fallen=fallen,
        time_upright=time_upright,
        turn_rate=turn_rate,
        speed=speed,
        sm=sm,
        steps=np.zeros(n, dtype=np.int64) if steps is None else np.asarray(steps, dtype=np.int64),
    )
