"""The run directory's pictures: archive heatmaps in the style of the paper's Fig. 3 and metric curves in the
style of its Fig. 4 (one run, so lines rather than medians)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dyretkit.evolve.rundir import ArchiveSnapshot  # noqa: E402
from dyretkit.fsutil import atomic_path  # noqa: E402
from dyretkit.heatmap import draw_fitness_grid  # noqa: E402


def save_heatmap(path: Path, grid: np.ndarray, turn_range: tuple[float, float], speed_range: tuple[float, float],
                 title: str,
                 snap: ArchiveSnapshot | None = None) -> None:
    """grid (n_turn, n_speed) normalised fitness, NaN empty or fallen. Turn rate on x, speed on y as in
    the paper; bright yellow is high fitness (viridis). With the archive `snap`, cells whose elite fell get
    their own colour and every elite's descriptors are dotted in (`dyretkit.heatmap`)."""
    fig, ax = plt.subplots(figsize=(5.6, 4.6), dpi=100)
    try:
        fallen: np.ndarray | None = None
        points: np.ndarray | None = None
        if snap is not None:
            fell = np.zeros(grid.size, dtype=bool)
            fell[np.asarray(snap.index)[np.asarray(snap.fallen, dtype=bool)]] = True
            fallen = fell.reshape(grid.shape)
            points = np.column_stack([snap.turn_rate, snap.speed])
        im = draw_fitness_grid(ax, grid, turn_range, speed_range, fallen=fallen, points=points)
        ax.set_title(title, fontsize=10)
        fig.colorbar(im, ax=ax, label="normalised fitness")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


CURVES = (("precision", "precision"), ("coverage", "coverage"), ("reliability", "reliability"),
          ("qd_score", "QD score\n(sum of norm. fitness)"))


def save_metric_curves(path: Path, rows: list[dict], upgrades: list[dict], title: str) -> None:
    """One panel per map metric of metrics.csv (CURVES): the QD score the CSV holds is drawn too, not
    only the three of the paper's Fig. 4."""
    gens = [r["generation"] for r in rows]
    fig, axes = plt.subplots(len(CURVES), 1, figsize=(6, 9), dpi=100, sharex=True)
    try:
        for ax, (key, label) in zip(axes, CURVES, strict=True):
            ax.plot(gens, [r[key] for r in rows], lw=1.5)
            for u in upgrades:
                ax.axvline(u["generation"] + 0.5, color="grey", ls="--", lw=0.8)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[0].set_title(title, fontsize=10)
        axes[-1].set_xlabel("generation (dashed: upgrade)")
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
