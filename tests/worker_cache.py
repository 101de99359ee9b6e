"""One evaluation per test run, not one per pytest-xdist worker. No tests here.

A helper library (the runtime tests' sampled library: 128 genomes walked 10 s) is built in whichever
processes run a test that needs it, and with `-n 2` that is both workers: the same deterministic
evaluation twice. Here the first worker to ask evaluates and stores the labels in the run's shared
temporary directory (pytest-xdist's pattern: the parent of each worker's basetemp), under a lock the
other worker waits on; the other then reads them. A genome's labels depend only on its parameters and the
evaluation settings (docs/evaluation.md), and the file is named by both, so what is read is what the
worker would have computed, bit for bit. Without xdist (one process) nothing is written.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from dataclasses import fields
from pathlib import Path

import numpy as np
from conftest import SHARED_DIR_ENV

from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.lab.sampled import evaluate_here


def shared_evaluation(params: np.ndarray, cfg: EvalConfig, workers: int) -> EvalResult:
    """`evaluate_here(params, cfg, workers)`, computed once per test run across the xdist workers."""
    shared = os.environ.get(SHARED_DIR_ENV)
    if not shared:
        return evaluate_here(params, cfg, workers)
    shared_dir = Path(shared)
    params = np.ascontiguousarray(params, dtype=np.float64)
    key = hashlib.sha256(params.tobytes() + json.dumps(cfg.to_dict(), sort_keys=True).encode()).hexdigest()[:20]
    stored = shared_dir / f"evaluation-{key}.npz"
    with open(shared_dir / f"evaluation-{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or by the kernel if the worker dies
        if stored.exists():
            with np.load(stored, allow_pickle=False) as z:
                return EvalResult(**{f.name: z[f.name] for f in fields(EvalResult)})
        r = evaluate_here(params, cfg, workers)
        part = stored.with_suffix(".part.npz")
        np.savez(part, **{f.name: np.asarray(getattr(r, f.name)) for f in fields(EvalResult)})
        os.replace(part, stored)  # whole or not at all, should the worker be killed while writing
        return r
