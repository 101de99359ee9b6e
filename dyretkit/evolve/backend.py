"""Where a generation is evaluated: local worker processes (the evaluator's pool) or a running
`dask.distributed` scheduler. Both hand `evaluate_params` the same slices; the evaluator is deterministic per
genome, so the archive does not depend on which back-end (or how many workers) ran it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dyretkit.errors import UserError
from dyretkit.evaluate import EvalConfig, EvalResult, Evaluator
from dyretkit.evaluate.robust import evaluate_genomes


class LocalBackend:
    """Evaluation in this machine's worker processes (the evaluator's pool): the default, and what the tests
    and benchmarks measure."""

    def __init__(self, cfg: EvalConfig, workers: int | None):
        self.evaluator = Evaluator(cfg, workers=workers)
        self.workers = self.evaluator.workers
        self.name = f"local ({self.workers} worker{'s' if self.workers != 1 else ''})"

    def evaluate(self, params: np.ndarray, which: Sequence[int] | None = None) -> EvalResult:
        """Evaluate genomes (n, 5, 12) on the local pool; `which` picks the config's scenarios by index."""
        return self.evaluator.evaluate(params, which)

    def close(self) -> None:
        """Stop the worker processes."""
        self.evaluator.close()


class DaskBackend:
    """Evaluation on a running dask.distributed scheduler, for budgets one machine cannot run in time; each
    task is `evaluate_genomes` on a slice, as a local worker runs it, so results match the local backend
    exactly."""

    def __init__(self, cfg: EvalConfig, address: str):
        try:
            from dask.distributed import Client
        except ImportError:
            raise UserError("--dask needs dask.distributed: pip install 'dyretkit[dask]'") from None
        try:  # a malformed address is refused before a Client exists: a half-built one hung 20 s at exit
            from distributed.comm.addressing import parse_address, parse_host_port

            scheme, location = parse_address(address)
            if scheme in ("tcp", "tls", "ws", "wss"):
                parse_host_port(location)
        except ValueError as exc:
            raise UserError(f"--dask {address}: not a scheduler address ({exc})") from None
        try:
            self.client = Client(address, timeout=10, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--dask {address}: cannot reach the scheduler ({exc.__class__.__name__}: {exc})") from None
        self.cfg = cfg.to_dict()
        self.name = f"dask {address}"

    @property
    def workers(self) -> int:
        """Workers the scheduler has now (at least one): asked each time, because a cluster grows and shrinks
        during a run."""
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def evaluate(self, params: np.ndarray, which: Sequence[int] | None = None) -> EvalResult:
        """Evaluate genomes on the cluster, sliced into about four tasks per worker so a slow worker does not
        hold the generation, gathered back in input order."""
        params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
        nslices = max(1, min(len(params), self.workers * 4))
        slices = np.array_split(params, nslices)
        futures = self.client.map(evaluate_genomes, slices, [self.cfg] * nslices, [which] * nslices, pure=False)
        return EvalResult.concat(self.client.gather(futures))

    def close(self) -> None:
        """Disconnect from the scheduler; the cluster itself is the user's and keeps running."""
        self.client.close()


Backend = LocalBackend | DaskBackend  # what a run evaluates on; both have name, workers, evaluate, close


def open_backend(cfg: EvalConfig, workers: int | None = None, dask_address: str | None = None) -> Backend:
    """The back-end a run asked for (`--dask ADDRESS` or `--workers N`), refusing a worker count below one in
    one line before any process starts."""
    if dask_address:
        return DaskBackend(cfg, dask_address)
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    return LocalBackend(cfg, workers)
