"""The paper's MAP-Elites variation as a pyribs emitter: uniform parent selection from the archive, Gaussian
mutation (sigma, per-gene probability, no recombination) of the genes the current stage leaves free.

The emitter owns its numpy Generator (pyribs' own `sample_elites` draws from the archive's RNG, which a
checkpoint could not restore without reaching into private state), and sorts the elites by cell before
drawing, so a resumed run, whose archive was rebuilt in another insertion order, draws the same parents.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from ribs.archives import ArchiveBase
from ribs.emitters import EmitterBase
from ribs.typing import BatchData

from dyretkit.evolve.plan import StagePlan


class StageMutationEmitter(EmitterBase):
    """The paper's mutation-only MAP-Elites step as a pyribs emitter, restricted to the genes the current
    stage frees, with its own RNG so a checkpoint restores it exactly."""

    def __init__(self, archive: ArchiveBase, plan: StagePlan, *, sigma: float, probability: float, batch: int, init: int,
                 rng: np.random.Generator):
        super().__init__(archive, solution_dim=plan.solution_dim, bounds=[(0.0, 1.0)] * plan.solution_dim,
                         lower_bounds=None, upper_bounds=None)
        self.plan = plan
        self.sigma = float(sigma)
        self.probability = float(probability)
        self.batch = int(batch)
        self.init = int(init)
        self.rng = rng
        self.stage = 0
        self.next_size: int | None = None  # set by the run loop to cut a generation at a stage boundary
        self.last_status = np.zeros(0, dtype=np.int32)  # add status of the last batch (0 no, 1 improved, 2 new)

    def upgrade(self, stage: int) -> None:
        """Free the next stage's genes. Nothing stored changes: every solution already is a full vector."""
        self.stage = int(stage)

    def ask(self) -> np.ndarray:
        """The next batch of full gene vectors: random genomes while the archive is empty (the initial
        population), else mutated copies of uniformly drawn elites."""
        k = self.plan.layouts[self.stage].size
        if self.archive.empty:
            genes = self.rng.random((self.next_size or self.init, k))
        else:
            n = self.next_size or self.batch
            data = self.archive.data(["index", "solution"])
            order = np.argsort(data["index"], kind="stable")
            elites = data["solution"][order]
            parents = self.plan.project(self.stage, elites[self.rng.integers(0, len(elites), size=n)])
            mask = self.rng.random((n, k)) < self.probability
            noise = self.rng.normal(0.0, self.sigma, size=(n, k))
            genes = np.clip(parents + np.where(mask, noise, 0.0), 0.0, 1.0)
        return self.plan.expand(self.stage, genes)

    def tell(self, solution: ArrayLike, objective: ArrayLike, measures: ArrayLike, add_info: BatchData,
             **fields: ArrayLike) -> None:
        """Keep the archive's add status of the batch just evaluated (metrics.csv's `improved` counts from
        it); the mutation itself learns nothing."""
        self.last_status = np.asarray(add_info["status"])
