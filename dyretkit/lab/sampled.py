"""A library without evolution: random genomes, evaluated, the upright ones kept.

For tests and benchmarks while no exported library is at hand. Not a substitute for `dyret evolve`:
coverage is patchy, which is exactly what selection, saturation and the closed loop must cope with.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.evaluate.workers import Evaluator  # the defining module: the package's lazy names are untyped
from dyretkit.gait import builtin_layout
from dyretkit.library.primitive import Primitive, PrimitiveLibrary

DEFAULT_RANGES = {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}  # the archive's default box


def evaluate_here(params: np.ndarray, cfg: EvalConfig, workers: int) -> EvalResult:
    """The labels of `params` from this process's own evaluator pool."""
    with Evaluator(cfg, workers=workers) as ev:
        return ev.evaluate(params)


def sampled_library(counts: dict[str, int] | None = None, seed: int = 0, duration_s: float = 10.0,
                    workers: int = 2,
                    evaluate: Callable[[np.ndarray, EvalConfig, int], EvalResult] = evaluate_here) -> PrimitiveLibrary:
    """`counts` random genomes per layout, evaluated for `duration_s`, fallen ones dropped: a library
    with gaps, reproducible from `seed`, for when no exported library is at hand. `evaluate` labels the
    genomes (a test run's workers share one evaluation of them instead of each making its own)."""
    counts = counts or {"simple": 8, "medium": 60, "complex": 60}
    rng = np.random.default_rng(seed)
    params, layouts = [], []
    for name, n in counts.items():
        lay = builtin_layout(name)
        params.append(lay.params(rng.random((n, lay.size))))
        layouts += [name] * n
    P = np.concatenate(params)
    r = evaluate(P, EvalConfig(duration_s=duration_s), workers)
    prims = [Primitive(id=f"{layouts[i]}-{i:03d}", params=P[i], turn_rate=float(r.turn_rate[i]),
                       speed=float(r.speed[i]), fitness=float(r.fitness[i]),
                       normalized_fitness=float(r.normalized_fitness[i]), layout=layouts[i])
             for i in range(len(P)) if not r.fallen[i]]
    return PrimitiveLibrary("sampled", f"0.0.{seed}", prims, dict(DEFAULT_RANGES),
                            manifest={"made_by": "dyretkit.lab.sampled", "seed": seed})
