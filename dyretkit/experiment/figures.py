"""The paper's figures 3, 4 and 5 from an `Analysis`, as PNG (matplotlib, Agg, written atomically)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dyretkit.experiment.analysis import Analysis, RunData  # noqa: E402
from dyretkit.experiment.stats import ALPHA, PairTest, pairwise_ranksums  # noqa: E402
from dyretkit.fsutil import atomic_path  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

LABELS = {"simple": "Simple", "medium": "Medium", "complex": "Complex", "incremental": "Incr",
          "incremental2": "Incr 2", "incremental3": "Incr 3"}
TITLES = {"coverage": "Coverage", "precision": "Precision", "reliability": "Reliability",
          "paper_coverage": "Coverage (share of grid)", "paper_precision": "Precision (mean fitness)",
          "paper_reliability": "Reliability (mean over grid)"}


def label(config: str) -> str:
    """The paper's name for a configuration (Simple, Incr 2, ...) on figures; an unknown one is shown
    as given."""
    return LABELS.get(config, config)


def _colors(configs: list[str]) -> dict[str, tuple]:
    cmap = plt.get_cmap("tab10")
    return {c: cmap(i % 10) for i, c in enumerate(configs)}


def _save(fig: Figure, path: Path) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def representative(an: Analysis, config: str, metric: str = "reliability") -> RunData:
    """The run whose final `metric` is nearest the configuration's median (ties: the lowest repetition)."""
    runs = [r for r in an.runs if r.config == config]
    finals = an.values(config, metric)
    med = np.nanmedian(finals) if np.any(~np.isnan(finals)) else 0.0
    dist = np.where(np.isnan(finals), np.inf, np.abs(finals - med))
    return runs[int(np.argmin(dist))]


def map_generations(an: Analysis) -> list[int]:
    """Fig. 3's columns: the start, every upgrade point of any configuration, and the end."""
    gens = {int(r.generations[0]) for r in an.runs} | {int(r.generations[-1]) for r in an.runs}
    for r in an.runs:
        gens.update(r.upgrades)
    return sorted(gens)


def fig_maps(an: Analysis, path: Path) -> Path:
    """Fig. 3: the map of a representative run per configuration at the start, each upgrade and the end."""
    configs = an.configs
    cols = map_generations(an)
    fig, axes = plt.subplots(len(configs), len(cols), figsize=(2.3 * len(cols) + 1.2, 2.1 * len(configs) + 0.6),
                             squeeze=False, sharex=True, sharey=True)
    image = None
    for i, config in enumerate(configs):
        run = representative(an, config)
        gens = run.generations.tolist()
        for j, gen in enumerate(cols):
            ax = axes[i, j]
            # the latest snapshot at or before `gen` (a run may lack that exact generation)
            k = max((n for n, g in enumerate(gens) if g <= gen), default=None)
            if k is not None:
                grid = run.maps[k].reshape(run.dims)  # (turn, speed)
                image = ax.imshow(grid.T, origin="lower", aspect="auto", extent=run.extent, vmin=0.0, vmax=1.0,
                                  cmap="viridis", interpolation="nearest")
                ax.set_facecolor("#eeeeee")
            mark = " (upgrade)" if gen in run.upgrades else ""
            if i == 0 or mark:
                ax.set_title(f"gen {gen}{mark}", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{label(config)}\n{run.name}\nspeed (m/s)", fontsize=8)
            if i == len(configs) - 1:
                ax.set_xlabel("turn rate (rad/s)", fontsize=8)
            ax.tick_params(labelsize=7)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label="normalised fitness")
    fig.suptitle("Maps of a representative run (final reliability nearest the median); grey = empty or fallen",
                 fontsize=9)
    return _save(fig, path)


def _brackets(ax: Axes, data: list[np.ndarray], configs: list[str], tests: Sequence[PairTest]) -> None:
    """Bracket and asterisk over every significantly different pair (p_holm < ALPHA)."""
    finite = [v[~np.isnan(v)] for v in data]
    top = max((float(v.max()) for v in finite if v.size), default=1.0)
    span = max(top - min((float(v.min()) for v in finite if v.size), default=0.0), 1e-6)
    level = top + 0.06 * span
    pos = {c: i + 1 for i, c in enumerate(configs)}
    for t in tests:
        if not t.significant:
            continue
        x1, x2 = pos[t.a], pos[t.b]
        ax.plot([x1, x1, x2, x2], [level, level + 0.02 * span, level + 0.02 * span, level], color="k", lw=0.8)
        ax.text((x1 + x2) / 2, level + 0.02 * span, "*", ha="center", va="bottom", fontsize=10)
        level += 0.08 * span


def _boxes(ax: Axes, an: Analysis, metric: str, generation: int | None, colors: dict[str, tuple]) -> None:
    configs = an.configs
    data = [an.values(c, metric, generation) for c in configs]
    clean = [v[~np.isnan(v)] for v in data]
    bp = ax.boxplot([v if v.size else [np.nan] for v in clean], patch_artist=True, widths=0.6)
    for patch, c in zip(bp["boxes"], configs, strict=True):
        patch.set_facecolor(colors[c])
        patch.set_alpha(0.6)
    for i, v in enumerate(clean):  # every repetition as a dot: with few repetitions the box alone misleads
        ax.scatter(np.full(v.size, i + 1.0), v, s=8, color="k", zorder=3)
    ax.set_xticks(range(1, len(configs) + 1), [label(c) for c in configs], rotation=35, fontsize=8)
    tests = pairwise_ranksums(dict(zip(configs, data, strict=True)))
    _brackets(ax, data, configs, tests)
    if not any(t.significant for t in tests):
        ax.set_xlabel(f"no pair differs at p < {ALPHA:g} (Holm)", fontsize=7)


def fig_metrics(an: Analysis, path: Path, metrics: Sequence[str] = ("precision", "coverage", "reliability")) -> Path:
    """Fig. 4: median (and IQR band) over generations with upgrade points marked; final box plots with
    pairwise Holm-adjusted rank-sum tests (`*`: p < ALPHA)."""
    configs = an.configs
    colors = _colors(configs)
    fig, axes = plt.subplots(len(metrics), 2, figsize=(11, 3.2 * len(metrics)),
                             gridspec_kw={"width_ratios": [2.2, 1]}, squeeze=False)
    for i, metric in enumerate(metrics):
        ax = axes[i, 0]
        for c in configs:
            gens, vals = an.curves(c, metric)
            if vals.size == 0:
                continue
            with np.errstate(all="ignore"):
                med = np.nanmedian(vals, axis=0)
                lo, hi = np.nanpercentile(vals, [25, 75], axis=0)
            ax.plot(gens, med, color=colors[c], label=label(c), lw=1.5)
            ax.fill_between(gens, lo, hi, color=colors[c], alpha=0.12, lw=0)
            ups = sorted({u for r in an.runs if r.config == c for u in r.upgrades})
            for u in ups:
                ax.axvline(u, color=colors[c], ls="--", lw=0.8, alpha=0.8)
                k = int(np.searchsorted(gens, u))
                if k < len(gens):
                    ax.plot(gens[k], med[k], marker="^", color=colors[c], ms=6)
        ax.set_ylabel(TITLES.get(metric, metric))
        ax.set_xlabel("generation")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=8, ncol=3)
            ax.set_title("median over repetitions (band: IQR); dashed line, triangle: upgrade", fontsize=9)
        bx = axes[i, 1]
        _boxes(bx, an, metric, None, colors)
        bx.set_title(f"{TITLES.get(metric, metric)}, final generation", fontsize=9)
        bx.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return _save(fig, path)


def fig_initial(an: Analysis, path: Path, metrics: Sequence[str] = ("precision", "coverage")) -> Path:
    """Fig. 5: precision and coverage of the initial population (the first snapshot of each run)."""
    gen0 = int(min(r.generations[0] for r in an.runs))
    colors = _colors(an.configs)
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        _boxes(ax, an, metric, gen0, colors)
        ax.set_title(f"{TITLES.get(metric, metric)}, initial population (gen {gen0})", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return _save(fig, path)


def write_figures(an: Analysis, out_dir: Path) -> list[Path]:
    """The paper's Fig. 3 (maps) and Fig. 4 (metric curves) for this experiment; returns the files written."""
    out_dir = Path(out_dir)
    paths = [
        fig_maps(an, out_dir / "fig3_maps.png"),
        fig_metrics(an, out_dir / "fig4_metrics.png"),
        fig_metrics(an, out_dir / "fig4_paper_metrics.png",
                    metrics=("paper_precision", "paper_coverage", "paper_reliability")),
        fig_initial(an, out_dir / "fig5_initial.png"),
        fig_initial(an, out_dir / "fig5_paper_initial.png", metrics=("paper_precision", "paper_coverage")),
    ]
    return paths
