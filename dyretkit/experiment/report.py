"""Everything an experiment directory reports, recomputed from its run directories: per-run per-generation
metrics (metrics.csv), the reference map (reference.npz), the results table (results.csv, results.md) and the
figures (figures/*.png). Recomputing from the runs means one command regenerates all of it after a resume."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.experiment.analysis import Analysis, RunData, analyse, load_run
from dyretkit.experiment.design import Experiment
from dyretkit.experiment.figures import write_figures
from dyretkit.experiment.metrics import ALL_METRICS
from dyretkit.experiment.runner import is_complete
from dyretkit.experiment.table import write_tables
from dyretkit.fsutil import atomic_path, atomic_write_text

METRICS_FIELDS = ("config", "rep", "seed", "run", "generation", "evals", "filled", *ALL_METRICS)


def metrics_csv(an: Analysis) -> str:
    """Every run's metrics at every snapshot generation as CSV (six significant digits): the numbers behind
    the statistics and figures, for anyone who wants to redo them with other tools."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=METRICS_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in an.rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buf.getvalue()


def load_experiment_runs(out: Path, exp: Experiment) -> tuple[list[RunData], list[str]]:
    """The complete runs of an experiment (in configuration, then repetition order) and the names of the others."""
    runs, missing = [], []
    for spec in exp.runs():
        d = out / "runs" / spec.name
        if is_complete(d):
            runs.append(load_run(d, config=spec.key, rep=spec.rep, seed=spec.seed))
        else:
            missing.append(spec.name)
    return runs, missing


def write_report(out: Path) -> tuple[Analysis, list[str]]:
    """Analyse the complete runs of experiment directory `out` and write every result file. Returns the analysis
    and the runs left out because they are not complete (a partial report says so in its title)."""
    out = Path(out)
    exp = Experiment.load(out)
    runs, missing = load_experiment_runs(out, exp)
    if not runs:
        raise UserError(f"{out}: no complete run to analyse yet")
    an = analyse(runs)
    atomic_write_text(out / "metrics.csv", metrics_csv(an))
    with atomic_path(out / "reference.npz") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, reference=an.reference, dims=np.array(runs[0].dims))
    title = "Results"
    if missing:
        title += f" (partial: {len(runs)} of {len(runs) + len(missing)} runs complete)"
    write_tables(an, out / "results.csv", out / "results.md", title=title)
    write_figures(an, out / "figures")
    return an, missing
