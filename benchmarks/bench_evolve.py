"""Overhead of the search itself (archive + emitter + the loop's bookkeeping) per generation, against the
time the same generation spends evaluating. The overhead must stay negligible: the evaluator is the cost.

    python benchmarks/bench_evolve.py [--config incremental] [--generations 50] [--workers 2]

The archive is first filled to every cell (synthetic objectives and descriptors: the archive's cost depends on
how full it is, not on where the numbers came from), so the timings are the worst case of a late generation.
The evaluation baseline is one real batch of the config's batch size on the local workers.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dyretkit.evolve import load_config
from dyretkit.evolve.backend import LocalBackend
from dyretkit.evolve.checkpoint import save_checkpoint
from dyretkit.evolve.metrics import archive_metrics
from dyretkit.evolve.run import _metrics_csv, _Run, elites_of, snapshot_of
from dyretkit.fsutil import atomic_write_text


def _ms(samples: list[float]) -> str:
    return f"{1e3 * statistics.median(samples):8.2f} ms (max {1e3 * max(samples):.2f})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="incremental")
    ap.add_argument("--generations", type=int, default=50)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--eval-repeats", type=int, default=1)
    args = ap.parse_args()

    cfg = load_config(args.config)
    tmp = Path(tempfile.mkdtemp(prefix="bench-evolve-"))
    run = _Run(cfg, tmp, "bench", None, "bench")
    rng = np.random.default_rng(1)
    plan = run.plan
    lo, hi = np.array([cfg.turn_range[0], cfg.speed_range[0]]), np.array([cfg.turn_range[1], cfg.speed_range[1]])

    def fake_tell(n: int, stage: int) -> None:
        meas = lo + rng.random((n, 2)) * (hi - lo)
        nf = rng.random(n)
        run.scheduler.tell(10.0 + 0.1 * nf, meas, normalized_fitness=nf, fallen=rng.random(n) < 0.1,
                           time_upright=np.full(n, 10.0), origin=np.full(n, stage, np.int32))

    run.emitter.next_size = 20 * cfg.cells
    run.scheduler.ask()
    fake_tell(20 * cfg.cells, 0)  # fills (almost) every cell
    filled = len(run.archive)

    ask, tell, book, upgrade, ckpt = [], [], [], [], []
    rows = []
    for g in range(args.generations):
        stage = min(len(plan.layouts) - 1, g * len(plan.layouts) // args.generations)
        if stage != run.emitter.stage:
            t = time.perf_counter()
            run.emitter.upgrade(stage)
            upgrade.append(time.perf_counter() - t)
        run.emitter.next_size = cfg.batch
        t = time.perf_counter()
        sols = run.scheduler.ask()
        plan.params(sols)
        ask.append(time.perf_counter() - t)
        t = time.perf_counter()
        fake_tell(len(sols), stage)
        tell.append(time.perf_counter() - t)
        t = time.perf_counter()
        snap = snapshot_of(run.archive, plan, stage)
        rows.append({"generation": g, "evals": g, "evals_after_init": g, "stage": stage, "layout": "x",
                     **archive_metrics(snap, cfg.cells), "new_cells": 0, "improved": 0, "elapsed_s": 0.0})
        atomic_write_text(tmp / "metrics.csv", _metrics_csv(rows))
        book.append(time.perf_counter() - t)
        t = time.perf_counter()
        save_checkpoint(tmp, elites_of(run.archive), {"generation": g, "rng": rng.bit_generator.state})
        ckpt.append(time.perf_counter() - t)

    params = plan.params(rng.random((cfg.batch, plan.solution_dim)))
    backend = LocalBackend(cfg.eval, workers=args.workers)
    try:
        backend.evaluator.warm_up()
        evals = []
        for _ in range(args.eval_repeats):
            t = time.perf_counter()
            backend.evaluate(params)
            evals.append(time.perf_counter() - t)
    finally:
        backend.close()

    per_gen = statistics.median(ask) + statistics.median(tell) + statistics.median(book)
    ev = statistics.median(evals)
    print(f"config {cfg.name}: grid {cfg.dims[0]}x{cfg.dims[1]} ({filled} cells filled), batch {cfg.batch}, "
          f"{plan.solution_dim} genes; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"  ask (parents + mutation + expand + phenotype)  {_ms(ask)}")
    print(f"  tell (archive add)                             {_ms(tell)}")
    print(f"  snapshot + metrics + metrics.csv               {_ms(book)}")
    print(f"  checkpoint (every {cfg.checkpoint_every} generations)             {_ms(ckpt)}")
    print(f"  upgrade                                        {_ms(upgrade) if upgrade else 'n/a'}")
    print(f"  evaluation of one batch ({cfg.batch} x {cfg.eval.duration_s:g} s, {args.workers} workers) "
          f"{ev:8.2f} s  <- baseline")
    print(f"  overhead per generation: {1e3 * per_gen:.2f} ms = {100 * per_gen / ev:.3f} % of evaluation")
    return 0


if __name__ == "__main__":
    sys.exit(main())
