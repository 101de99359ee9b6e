"""The sampling study that fixed C, the descriptor ranges, the amplitude ranges and the grid
(docs/sampling-study.md): random genomes per layout, as the paper's initial population is."""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.evaluate.workers import Evaluator
from dyretkit.gait import builtin_layout

GRID = (20, 20)
RANGES = {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}


def initial_map_metrics(turn: np.ndarray, speed: np.ndarray, norm: np.ndarray) -> tuple[float, float]:
    """Coverage and precision of the map these non-fallen gaits would fill (the paper's Fig. 5)."""
    nx, ny = GRID
    (tlo, thi), (slo, shi) = RANGES["turn_rate"], RANGES["speed"]
    ix = np.clip(((turn - tlo) / (thi - tlo) * nx).astype(int), 0, nx - 1)
    iy = np.clip(((speed - slo) / (shi - slo) * ny).astype(int), 0, ny - 1)
    best: dict[int, float] = {}
    for c, f in zip(ix * ny + iy, norm, strict=True):
        best[int(c)] = max(best.get(int(c), -np.inf), float(f))
    if not best:
        return 0.0, 0.0
    return len(best) / (nx * ny), float(np.mean(list(best.values())))


def run_study(layouts: list[str], n: int = 500, seed: int = 0, workers: int | None = None,
              duration_s: float = 10.0, batch: int = 100) -> dict:
    """Random genomes per layout through the real evaluator, summarised as the percentiles and shares
    docs/sampling-study.md quotes: the figures that fixed C, the descriptor ranges and the grid come from
    this function, so they can be made again with other settings."""
    cfg = EvalConfig(duration_s=duration_s)
    report: dict = {"n": n, "seed": seed, "eval": cfg.to_dict(), "grid": list(GRID),
                    "ranges": {k: list(v) for k, v in RANGES.items()}, "layouts": {}}
    t0 = time.perf_counter()
    total = 0
    pcts = [1, 5, 50, 95, 99]
    with Evaluator(cfg, workers=workers) as ev, tqdm(total=n * len(layouts), unit="eval", desc="study") as bar:
        for name in layouts:
            layout = builtin_layout(name)
            genes = np.random.default_rng(seed).random((n, layout.size))
            parts = []
            for i in range(0, n, batch):
                parts.append(ev.evaluate(layout.params(genes[i:i + batch])))
                bar.update(len(parts[-1]))
                bar.set_postfix(layout=name)
            r = EvalResult.concat(parts)
            total += n
            ok = ~r.fallen
            if not ok.any():
                ok = np.ones_like(ok)  # report the spans of the fallen rather than nothing
            cov, prec = initial_map_metrics(r.turn_rate[ok], r.speed[ok], r.normalized_fitness[ok])
            report["layouts"][name] = {
                "non_fallen_share": float((~r.fallen).mean()),
                "mean_time_upright": float(r.time_upright.mean()),
                "turn_rate_p": np.percentile(r.turn_rate[ok], pcts).round(4).tolist(),
                "speed_p": np.percentile(r.speed[ok], pcts).round(4).tolist(),
                "sm_p": np.percentile(r.sm[ok], pcts).round(5).tolist(),
                "share_sm_below_c": float((r.sm[ok] < cfg.stability_c).mean()),
                "median_normalized_fitness": float(np.median(r.normalized_fitness[ok])),
                "coverage": cov,
                "precision": prec,
                "steps_per_eval": float(r.steps.mean()),
            }
    report["evaluations"] = total
    report["seconds"] = time.perf_counter() - t0
    report["percentiles"] = pcts
    return report
