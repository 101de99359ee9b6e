"""From finished run directories to per-run, per-generation metrics against one reference map.

Reads only the run-directory contract of `dyret evolve` (run.json, metrics.csv, snapshots/gen_XXXXX.npz), so
it also analyses run directories that `dyret evolve` made on its own.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.evolve.metrics import archive_metrics  # the paper's plain metrics, as evolve logs them
from dyretkit.evolve.rundir import load_archive
from dyretkit.experiment.metrics import ALL_METRICS, cell_values, map_metrics, reference_map
from dyretkit.userdata import read_json

_SNAP = re.compile(r"^gen_(\d+)\.npz$")


@dataclass
class RunData:
    """One run's maps at every snapshot generation (flat dense maps, NaN = empty or fallen)."""

    name: str
    config: str
    rep: int
    seed: int | None
    path: Path
    dims: tuple[int, int]
    extent: tuple[float, float, float, float]  # turn rate lo, hi (x), speed lo, hi (y)
    generations: np.ndarray  # (g,) int, ascending
    maps: np.ndarray  # (g, cells)
    plain: list[dict]  # per generation: the paper's plain metrics (paper_coverage, ...)
    evals: np.ndarray  # (g,) evaluations done at each generation (NaN if metrics.csv lacks it)
    upgrades: list[int] = field(default_factory=list)  # last generation of each stage but the last
    stages: list[str] = field(default_factory=list)  # stage (layout) names in order


def _read_metrics_csv(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _upgrades(meta: dict, rows: list[dict]) -> list[int]:
    """Upgrade points: the last generation of each stage but the last (run.json `upgrades`, as evolve records
    them; its snapshot there shows the archive as the old stage left it). Falls back to where metrics.csv's
    `stage` column changes."""
    ups = meta.get("upgrades")
    if isinstance(ups, list) and all(isinstance(u, dict) and "generation" in u for u in ups):
        return [int(u["generation"]) for u in ups]
    out, last = [], None
    for r in rows:
        st, gen = r.get("stage"), r.get("generation")
        if st is None or gen in (None, ""):
            continue
        if last is not None and st != last:
            out.append(int(float(gen)) - 1)
        last = st
    return out


def load_run(path: str | Path, config: str | None = None, rep: int = 0, seed: int | None = None) -> RunData:
    """Load every snapshot of a run directory as dense maps."""
    path = Path(path)
    meta_path = path / "run.json"
    if not meta_path.is_file():
        raise UserError(f"{path}: not a run directory (no run.json)")
    meta = read_json(meta_path, "run.json")
    try:
        dims = tuple(int(d) for d in meta["grid"]["dims"])
        ranges = meta["grid"]["ranges"]
        extent = (*map(float, ranges["turn_rate"]), *map(float, ranges["speed"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise UserError(f"{meta_path}: unreadable run.json ({exc})") from None
    if len(dims) != 2:
        raise UserError(f"{meta_path}: grid.dims must have two entries")
    if len(extent) != 4:
        raise UserError(f"{meta_path}: grid.ranges.turn_rate and .speed must be [low, high]")
    snaps = sorted((int(m.group(1)), p) for p in (path / "snapshots").glob("gen_*.npz")
                   if (m := _SNAP.match(p.name)))
    if not snaps:
        raise UserError(f"{path}: no snapshots/gen_XXXXX.npz (run evolve with snapshots every generation)")
    ncells = dims[0] * dims[1]
    maps = np.empty((len(snaps), ncells))
    plain = []
    for i, (_, p) in enumerate(snaps):
        snap = load_archive(p)
        maps[i] = cell_values(snap, dims)
        met = archive_metrics(snap, ncells)
        plain.append({"paper_coverage": met["coverage"], "paper_precision": met["precision"],
                      "paper_reliability": met["reliability"]})
    rows = _read_metrics_csv(path / "metrics.csv")
    by_gen = {int(float(r["generation"])): r for r in rows if r.get("generation") not in (None, "")}
    gens = np.array([g for g, _ in snaps], dtype=np.int64)
    evals = np.array([float(by_gen[g]["evals"]) if g in by_gen and by_gen[g].get("evals") not in (None, "")
                      else np.nan for g in gens])
    upgrades = _upgrades(meta, rows)
    stages = [str(st.get("layout")) for st in meta.get("stages", []) if isinstance(st, dict)]
    return RunData(name=path.name, config=config or str(meta.get("config_name") or path.name), rep=rep,
                   seed=seed if seed is not None else meta.get("seed"), path=path, dims=dims, extent=extent,
                   generations=gens, maps=maps, plain=plain, evals=evals, upgrades=upgrades, stages=stages)


@dataclass
class Analysis:
    """Every run of an experiment against one reference map (the best of all runs per cell), so the paper's
    map metrics compare configurations on the same scale; the figures and tables read from here."""

    runs: list[RunData]
    reference: np.ndarray  # flat, best normalised fitness per cell over every snapshot of every run
    rows: list[dict]  # one per run and generation: config, rep, seed, run, generation, evals, metrics
    _index: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self._index = {(r["run"], r["generation"]): r for r in self.rows}

    @property
    def configs(self) -> list[str]:
        """The configurations present, in the order their runs were given (the order of the figures and
        tables, not alphabetical)."""
        seen: dict[str, None] = {}
        for r in self.runs:
            seen.setdefault(r.config, None)
        return list(seen)

    def values(self, config: str, metric: str, generation: int | None = None) -> np.ndarray:
        """One value per run of `config` at `generation` (None: each run's last snapshot)."""
        out = []
        for run in self.runs:
            if run.config != config:
                continue
            gen = int(run.generations[-1]) if generation is None else generation
            row = self._index.get((run.name, gen))
            out.append(row[metric] if row else np.nan)
        return np.asarray(out, dtype=np.float64)

    def curves(self, config: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
        """(generations, values (runs, g)) of a config's runs on the generations all of them have."""
        runs = [r for r in self.runs if r.config == config]
        common = sorted(set.intersection(*(set(r.generations.tolist()) for r in runs)))
        vals = np.array([[self._index[(run.name, g)][metric] for g in common] for run in runs], dtype=np.float64)
        return np.asarray(common), vals


def analyse(runs: list[RunData]) -> Analysis:
    """The reference map over all runs of all configurations, then every run's metrics at every snapshot."""
    if not runs:
        raise UserError("no finished runs to analyse")
    dims = {r.dims for r in runs}
    if len(dims) != 1:
        raise UserError(f"runs use different grids ({', '.join(map(str, sorted(dims)))}): a reference map "
                        "needs one grid")
    # archives only improve a cell, so the final maps would do; the max over every snapshot is safe anyway
    reference = reference_map(m for r in runs for m in r.maps)
    rows = []
    for run in runs:
        for i, gen in enumerate(run.generations):
            row = {"config": run.config, "rep": run.rep, "seed": run.seed, "run": run.name,
                   "generation": int(gen), "evals": float(run.evals[i])}
            row.update(map_metrics(run.maps[i], reference))
            row.update(run.plain[i])
            rows.append(row)
    assert all(k in rows[0] for k in ALL_METRICS)
    return Analysis(runs=runs, reference=reference, rows=rows)
