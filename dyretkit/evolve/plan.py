"""The stage plan: each stage's layout and the map between its genes and the run's full gene vector.

pyribs keeps one `solution_dim` for a whole run, so the archive stores every solution as the FINAL layout's
gene vector. A stage's genes are a tied subspace of that vector: `expand` (= `upgrade_genes(stage, final)`)
takes a stage genome to the full vector with an identical phenotype, `project` picks the stage genes back out
of it. Because every stored vector already is a final-layout vector, an upgrade rewrites nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dyretkit.errors import UserError
from dyretkit.gait import Layout, upgrade_genes

if TYPE_CHECKING:
    from dyretkit.evolve.config import EvolveConfig


@dataclass(frozen=True)
class StagePlan:
    """A run's stages as one fixed-size gene vector (pyribs needs one `solution_dim` for the run): each
    stage's layout, the final layout, and where each stage's genes sit in the final vector."""

    layouts: tuple[Layout, ...]  # one per stage
    final: Layout
    projections: tuple[np.ndarray, ...]  # per stage: index into the full vector of each stage gene

    @classmethod
    def from_config(cls, cfg: EvolveConfig, where: str = "config") -> StagePlan:
        """The plan of a run config, refusing in one line a stage that the next cannot upgrade exactly (an
        incremental run would otherwise change its elites' gaits at an upgrade)."""
        layouts = tuple(cfg.layout(s.layout) for s in cfg.stages)
        final = layouts[-1]
        # Probe with distinct values strictly inside (0, 1): a stage gene is recovered exactly from the full
        # vector only where upgrade_genes copies it into a final gene of the same range.
        projections = []
        for i, lay in enumerate(layouts):
            probe = np.linspace(0.2, 0.8, lay.size) if lay.size > 1 else np.array([0.37])
            try:
                full = upgrade_genes(lay, final, probe[None])[0]
                if i + 1 < len(layouts):
                    upgrade_genes(lay, layouts[i + 1], probe[None])
            except UserError as exc:
                raise UserError(f"{where}: stages[{i}] ({lay.name}) does not nest in the next stages: {exc}") from None
            proj = []
            for k, v in enumerate(probe):
                hits = np.flatnonzero(full == v)
                if len(hits) == 0:
                    raise UserError(f"{where}: stages[{i}] ({lay.name}): gene {k} has no gene of the same "
                                    f"parameter and range in the final layout {final.name}")
                proj.append(int(hits[0]))
            projections.append(np.array(proj, dtype=np.int64))
        return cls(layouts, final, tuple(projections))

    @property
    def solution_dim(self) -> int:
        """Length of the stored gene vector: the final layout's, in every stage."""
        return self.final.size

    def expand(self, stage: int, genes: np.ndarray) -> np.ndarray:
        """Stage genomes (n, k) -> full vectors (n, K) with the same setpoints."""
        return upgrade_genes(self.layouts[stage], self.final, genes)

    def project(self, stage: int, full: np.ndarray) -> np.ndarray:
        """Full vectors of elites made in stage <= `stage` -> that stage's genes (exact copies)."""
        return np.asarray(full)[:, self.projections[stage]]

    def params(self, full: np.ndarray) -> np.ndarray:
        """The phenotype (n, 5, 12) of full vectors: what is evaluated, in every stage."""
        return self.final.params(full)
