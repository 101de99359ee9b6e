"""Evaluation across processes: a pool of local workers, each with its own model, over slices of a batch.

Kept apart from the rollout (`evaluator`) and the scenarios (`robust`), which both sit below it: a
genome's label is computed the same way whatever process computes it, so the pool only splits and joins.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.evaluator import _sim_for, evaluate_params
from dyretkit.evaluate.result import EvalResult
from dyretkit.evaluate.robust import evaluate_genomes
from dyretkit.procutil import die_with_parent, worker_count
from dyretkit.robot.variation import Variation


def _init_worker() -> None:
    # one physics thread per process: the processes are the parallelism
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # a worker must not outlive a parent killed with SIGKILL (nothing else would reap it): ask Linux to
    # send it SIGTERM when the parent dies
    die_with_parent(signal.SIGTERM)


class Evaluator:
    """Evaluate batches on `workers` local processes (1 = in this process)."""

    def __init__(self, config: EvalConfig | None = None, workers: int | None = None):
        self.config = config or EvalConfig()
        self.config.validate()
        self.workers = worker_count(workers)
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            # fork: workers start in milliseconds and a user's script needs no __main__ guard; the
            # parent holds no physics threads (rollout runs without a persistent pool)
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context(method),
                                             initializer=_init_worker)
        return self._pool

    def evaluate(self, params: np.ndarray, which: Sequence[int] | None = None) -> EvalResult:
        """Labels of a batch: robust over the config's scenarios (or the scenarios `which`), or nominal."""
        params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
        if self.workers == 1 or len(params) <= 1:
            return evaluate_genomes(params, self.config, which)
        # several slices per worker, so that one slice full of long-lived gaits does not hold everyone up;
        # a genome's scenarios stay in one slice (its verdict can stop them all)
        nslices = min(len(params), self.workers * 4)
        slices = np.array_split(params, nslices)
        cfg = self.config.to_dict()
        n = len(slices)
        parts = list(self._executor().map(evaluate_genomes, slices, [cfg] * n, [which] * n))
        return EvalResult.concat(parts)

    def evaluate_scenarios(self, params: np.ndarray, variations: Sequence[Variation],
                           progress: Callable[[int], object] | None = None) -> EvalResult:
        """One single-scenario result per (params row, variation) pair, whatever robust settings the config
        holds: what a robustness suite or a certification needs. A row's result does not depend on its
        slice (docs/evaluation.md), so the split only balances the load and paces `progress`, which is
        handed the number of rows each finished slice held (a suite over a library runs for minutes)."""
        params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
        variations = list(variations)
        if len(variations) != len(params):
            raise ValueError(f"{len(params)} parameter rows but {len(variations)} variations")
        if len(params) == 0:
            return evaluate_params(params, self.config, variations)
        slices = self.workers * 4 if self.workers > 1 else (8 if progress is not None else 1)
        cuts = np.array_split(np.arange(len(params)), min(len(params), slices))
        local = self.workers == 1 or len(params) <= 1
        mapper = map if local else self._executor().map
        cfg: EvalConfig | dict = self.config if local else self.config.to_dict()
        parts = []
        for c, part in zip(cuts, mapper(evaluate_params, [params[c] for c in cuts], [cfg] * len(cuts),
                                        [[variations[i] for i in c] for c in cuts]), strict=True):
            parts.append(part)
            if progress is not None:
                progress(len(c))
        return EvalResult.concat(parts)

    def warm_up(self) -> None:
        """Start the worker processes now (so a benchmark does not time their start-up)."""
        if self.workers > 1:
            list(self._executor().map(_sim_for, [self.config] * self.workers))

    def close(self) -> None:
        """Stop the worker processes (idempotent). Pending work is cancelled: a closed evaluator is only ever
        closed on the way out."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
