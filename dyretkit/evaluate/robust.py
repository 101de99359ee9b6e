"""Robust labels: a genome's fitness, descriptors and fall verdict as statistics over seeded scenarios.

Each scenario is a `Variation` (start-pose noise plus a sample of the physics a real DyRET meets) drawn from
the genome's own bytes and the run's `scenario_seed`, so a genome meets the same scenarios whichever worker,
slice, back-end or resumed process evaluates it. All scenarios of a slice share one rollout; a genome's
scenarios stop as soon as its verdict is "fallen" (more than `fall_rate_max` of them fell), and nothing past
that verdict is read, so the label does not depend on how the rollout was chunked (docs/evaluation.md).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence

import numpy as np

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.evaluator import evaluate_params, simulate
from dyretkit.evaluate.result import EvalResult
from dyretkit.evaluate.traces import score
from dyretkit.robot.metadata import load_meta
from dyretkit.robot.variation import Variation


def scenario_seed(params: np.ndarray, run_seed: int, index: int) -> np.random.SeedSequence:
    """Scenario `index` of a genome: from its float64 parameters' bytes and the run's seed only."""
    digest = hashlib.sha256(np.ascontiguousarray(params, dtype=np.float64).tobytes()).digest()
    words = np.frombuffer(digest[:16], dtype=np.uint32).tolist()
    return np.random.SeedSequence([int(run_seed) & 0xFFFFFFFF, int(run_seed) >> 32, *words], spawn_key=(index,))


def sample_variation(rng: np.random.Generator, cfg: EvalConfig) -> Variation:
    """One scenario from the config's ranges. Every value is drawn whatever its range, in a fixed order,
    so that narrowing one range to a point does not change the others' draws."""
    meta = load_meta()
    u = rng.random(10 + meta.njoints + len(meta.legs))
    joints = u[10:10 + meta.njoints]
    legs = u[10 + meta.njoints:]

    def between(x: float, lo: float, hi: float) -> float:
        return lo + (hi - lo) * float(x)

    return Variation(
        friction=between(u[0], cfg.friction_min, cfg.friction_max),
        mass_scale=between(u[1], cfg.mass_scale_min, cfg.mass_scale_max),
        payload_kg=between(u[2], 0.0, cfg.payload_max_kg),
        # anywhere on the chassis plate (0.475 x 0.259 m), short of its edges
        payload_x_m=between(u[3], -0.15, 0.15), payload_y_m=between(u[4], -0.08, 0.08),
        servo_torque=between(u[5], cfg.servo_torque_min, cfg.servo_torque_max),
        servo_kp=between(u[6], cfg.servo_kp_min, cfg.servo_kp_max),
        latency_s=between(u[7], 0.0, cfg.latency_max_s),
        slope_rad=between(u[8], 0.0, cfg.slope_max_rad), slope_dir_rad=between(u[9], -math.pi, math.pi),
        start_noise_rad=cfg.start_noise_rad,
        joint_torque={j: between(x, cfg.joint_wear_min, 1.0) for j, x in zip(meta.joints, joints, strict=True)},
        leg_offset_mm={leg: between(x, -cfg.leg_offset_max_mm, cfg.leg_offset_max_mm)
                       for leg, x in zip(meta.legs, legs, strict=True)},
        seed=int(rng.integers(0, 2 ** 63 - 1)),
    )


def scenarios_of(params: np.ndarray, cfg: EvalConfig, which: Sequence[int]) -> list[Variation]:
    """The scenarios `which` (indices) of one genome (params (5, 12)). A label scenario (index below
    `cfg.label_scenarios`) keeps the nominal physics: only its start-pose noise is drawn."""
    out = []
    for i in which:
        v = sample_variation(np.random.default_rng(scenario_seed(params, cfg.scenario_seed, i)), cfg)
        out.append(Variation(start_noise_rad=v.start_noise_rad, seed=v.seed) if i < cfg.label_scenarios else v)
    return out


def spread_cells(speed_std: np.ndarray, turn_std: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    """A label's spread in grid cells: the mean of its two descriptors' std, each in its cell width."""
    return 0.5 * (np.asarray(speed_std) / cfg.cell_speed_m_s + np.asarray(turn_std) / cfg.cell_turn_rad_s)


def penalised(stab: np.ndarray, spread: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    """The normalised fitness of an upright label from its stability s and spread (cells), by the config's
    `spread_rule`. "subtract" is the first robust rule; it reaches 0 at s / penalty cells, and a cell whose
    candidates all sit there has nothing left to select on (docs/robustness.md, "Certification": the wide run).
    "divide" keeps every spread distinguishable and lets stability only break ties between equally held
    labels, since a controller relies on the label first."""
    stab, spread = np.asarray(stab, dtype=np.float64), np.asarray(spread, dtype=np.float64)
    if cfg.spread_rule == "divide":
        return (1.0 + stab) / 2.0 / (1.0 + cfg.spread_penalty * spread)
    return np.maximum(stab - cfg.spread_penalty * spread, 0.0)


def unpenalised(normalized: np.ndarray, spread: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    """The normalised fitness an upright label had before its spread was paid for: what a one-scenario
    screen (no spread) is compared with. The inverse of `penalised` where that is invertible; "subtract" at
    0 gives the bound s <= penalty * spread, the highest the label could have had."""
    normalized, spread = np.asarray(normalized, dtype=np.float64), np.asarray(spread, dtype=np.float64)
    if cfg.spread_rule == "divide":
        return normalized * (1.0 + cfg.spread_penalty * spread)
    return normalized + cfg.spread_penalty * spread


def allowed_falls(cfg: EvalConfig, k: int) -> int:
    """How many of k scenarios may fall with the genome still labelled upright."""
    return int(math.floor(cfg.fall_rate_max * k + 1e-9))


def evaluate_robust(params: np.ndarray, cfg: EvalConfig, which: Sequence[int] | None = None) -> EvalResult:
    """Robust labels of genomes (n, 5, 12) over their scenarios `which` (default: all `cfg.scenarios`)."""
    params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
    which = list(range(cfg.scenarios)) if which is None else [int(i) for i in which]
    n, k = len(params), len(which)
    variations = [v for p in params for v in scenarios_of(p, cfg, which)]
    rows = np.repeat(params, k, axis=0)
    group = np.repeat(np.arange(n), k)
    m = allowed_falls(cfg, k)
    samples, steps, fall_at = simulate(rows, cfg, variations, group=group, allowed_falls=m)
    labels = np.array([i < cfg.label_scenarios for i in which], dtype=bool)
    return aggregate(samples, steps, fall_at, cfg, n, k, labels if labels.any() else None)


def aggregate(samples: np.ndarray, steps: np.ndarray, fall_at: np.ndarray, cfg: EvalConfig, n: int,
              k: int, label_rows: np.ndarray | None = None) -> EvalResult:
    """Per-genome labels from k consecutive scenario rows each (docs/evaluation.md, "Robust labels").
    `label_rows` (k,) marks the nominal-physics scenarios that alone give the descriptors (None: all)."""
    S = samples.shape[1]
    m = allowed_falls(cfg, k)
    fa = fall_at.reshape(n, k)
    condemned = (fa < S).sum(axis=1) > m
    verdict = np.where(condemned, np.sort(fa, axis=1)[:, min(m, k - 1)], S)  # sample of the deciding fall
    horizon = np.where(condemned, verdict + 1, S)
    per = score(samples, cfg, steps, fall_at=fall_at, horizon=np.repeat(horizon, k))
    fell = per.fallen.reshape(n, k)
    up = ~fell
    use = np.where(up.any(axis=1, keepdims=True), up, True)  # the scenarios that stayed up (all, if none did)

    def stat(x: np.ndarray, f: Callable[..., np.ndarray]) -> np.ndarray:
        return f(np.where(use, x.reshape(n, k), np.nan), axis=1)

    # descriptors: the label scenarios that stayed up, if any did (a label describes the robot as modelled;
    # the other scenarios say how far a real one may stray from it: the spread and the verdict)
    describe = use
    if label_rows is not None:
        up_label = up & label_rows[None, :]
        describe = np.where(up_label.any(axis=1)[:, None], up_label, use)

    def label(x: np.ndarray) -> np.ndarray:
        return np.nanmedian(np.where(describe, x.reshape(n, k), np.nan), axis=1)

    turn, speed, sm = (label(x) for x in (per.turn_rate, per.speed, per.sm))
    turn_std, speed_std = stat(per.turn_rate, np.nanstd), stat(per.speed, np.nanstd)
    c = cfg.stability_c
    stab = np.where(sm < c, (c - sm) / c, 0.0)
    normalized = np.where(condemned, 0.0, penalised(stab, spread_cells(speed_std, turn_std, cfg), cfg))
    time_upright = np.where(condemned, verdict / cfg.sample_hz, cfg.duration_s)
    return EvalResult(
        fitness=time_upright + c * normalized, normalized_fitness=normalized, fallen=condemned,
        time_upright=time_upright, turn_rate=turn, speed=speed, sm=sm,
        steps=steps.reshape(n, k).sum(axis=1), speed_std=speed_std, turn_rate_std=turn_std,
        fall_rate=fell.sum(axis=1) / k, scenarios=np.full(n, k, dtype=np.int64))


def evaluate_genomes(params: np.ndarray, cfg: EvalConfig | dict | None = None,
                     which: Sequence[int] | None = None) -> EvalResult:
    """The unit of work for local and Dask workers: robust labels when the config asks for scenarios (or
    `which` names some), else the paper's single nominal evaluation, bit-identical to `evaluate_params`."""
    if not isinstance(cfg, EvalConfig):
        cfg = EvalConfig.from_dict(cfg)
    if which is None and not cfg.robust:
        return evaluate_params(params, cfg)
    return evaluate_robust(params, cfg, which)
