"""`dyret library robustness`: does a library keep its promises off the exact model it was evolved on?

Every primitive is simulated again under each condition of a suite (data: sim/suites/*.yaml, one
`Variation` per condition, optionally over several seeds) and compared with its label: the share of gaits
that stay within one grid cell of their labels (|delta| <= one cell width in each descriptor, and not
fallen), the share that fall, and label-error percentiles. This is the project's benchmark of the property
issue 12 asks for (docs/robustness.md).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.library import format as fmt
from dyretkit.library.location import refuse_inside
from dyretkit.library.primitive import PrimitiveLibrary, sample_ids
from dyretkit.procutil import worker_count
from dyretkit.resources import portable_path, resource_dir
from dyretkit.robot.variation import Variation
from dyretkit.schema import Custom, Field, ListOf, Maybe, Number, Record, Text, Where
from dyretkit.userdata import did_you_mean, read_yaml

PERCENTILES = (50, 90)
# seeds of one condition: a share over 1000 seeds is within ~2 points of its limit, and every seed is a
# re-simulation of every gait (1000 x the 56 gaits of 3.0.0: hours on a 2-core machine); 100 000 seeds were
# read and expanded into 5.6 million runs in memory before the first progress tick (docs/robustness.md)
MAX_SEEDS = 1000


def suites_dir() -> Path:
    """Where shipped suites live (through `resource_dir`, so a wheel install finds them too)."""
    return resource_dir("sim") / "suites"


def suite_names() -> list[str]:
    """The suites shipped under sim/suites/, for the command's help and its error message."""
    return sorted(p.stem for p in suites_dir().glob("*.yaml"))


@dataclass(frozen=True)
class Condition:
    """One named physics condition of a suite, drawn once per seed."""

    name: str
    variations: tuple[Variation, ...]  # one per seed (one if the condition draws nothing)


@dataclass(frozen=True)
class Suite:
    """A robustness suite read from sim/suites/: named conditions that a library is re-simulated under."""

    name: str
    description: str
    conditions: tuple[Condition, ...]
    path: Path


def suite_path(text: str, option: str = "--suite") -> Path:
    """`--suite` (or export's `--certify`, named by `option`): a name of sim/suites/ (`default`) or a YAML
    file."""
    p = Path(text)
    if p.suffix in (".yaml", ".yml") or os.sep in text or p.exists():
        if not p.is_file():
            raise UserError(f"{option} {text}: suite file not found")
        return p
    if not fmt.NAME_RE.match(text) or not (suites_dir() / f"{text}.yaml").is_file():
        raise UserError(f"{option} {text}: unknown suite{did_you_mean(text, suite_names())} "
                        f"(known: {', '.join(suite_names()) or 'none'}; or give a .yaml file)")
    return suites_dir() / f"{text}.yaml"


# A suite file as data (dyretkit.schema): names in the library format's grammar, so they print and file safely.
_VARIATION_DOC = Custom(lambda v, where: _mapping_or_empty(v, where), "a mapping of variation fields")
CONDITION = Record({
    "name": Field(fmt.NAME),
    "seeds": Field(Maybe(ListOf(Number(0, 2 ** 63, integer=True, open_hi=True), min_len=1, max_len=MAX_SEEDS,
                                distinct=True)), None),
    "variation": Field(_VARIATION_DOC, {}),
})
SUITE = Record({"name": Field(fmt.NAME), "description": Field(Text(), ""),
                "conditions": Field(ListOf(CONDITION, min_len=1))})


def _mapping_or_empty(v: object, where: Where) -> dict:
    if v is None:
        return {}
    if not isinstance(v, dict):
        where.fail("expected a mapping of variation fields")
    return v


def load_suite(text: str, option: str = "--suite") -> Suite:
    """A suite file, checked whole before anything is simulated: unknown keys, bad numbers and bad seeds
    are refused in one line naming the file and the condition."""
    path = suite_path(text, option)
    doc = read_yaml(path, "suite")
    root = Where(str(path))
    if not isinstance(doc, dict):
        root.fail("expected a mapping with 'conditions'")
    suite = SUITE({"name": path.stem, **doc}, root)
    out: list[Condition] = []
    for i, c in enumerate(suite["conditions"]):
        cw = root.key("conditions").item(i)
        if any(x.name == c["name"] for x in out):
            cw.key("name").fail(f"{c['name']!r} is used twice")
        vdoc, vw = c["variation"], cw.key("variation")
        if c["seeds"] is not None:
            if "seed" in vdoc:
                cw.fail("give either seeds (a list) or variation.seed, not both")
            variations = tuple(Variation.from_dict({**vdoc, "seed": s}, vw) for s in c["seeds"])
        else:
            variations = (Variation.from_dict(vdoc, vw),)
        out.append(Condition(c["name"], variations))
    return Suite(name=suite["name"], description=suite["description"], conditions=tuple(out), path=path)


# ---------------------------------------------------------------------------------------------- running


@dataclass
class ConditionResult:
    """How a library's gaits did under one condition against their labels, in the units the report prints."""

    name: str
    variation: dict  # the condition's fields (Variation.to_dict, without the seed)
    seeds: list[int]
    runs: int  # gaits x seeds
    within_cell: float  # share of runs within one grid cell of the label and not fallen
    fell: float  # share of runs that fell
    speed_err: dict[str, float | None]  # |delta speed| percentiles (m/s) over the runs that did not fall
    turn_rate_err: dict[str, float | None]  # |delta turn rate| percentiles (rad/s), the same
    worst: list[str] = field(default_factory=list)  # ids of the gaits that fell or left their cell

    def to_dict(self) -> dict:
        """The result as JSON (`--json`), with the units in the key names."""
        return {"name": self.name, "variation": self.variation, "seeds": self.seeds, "runs": self.runs,
                "within_one_cell": self.within_cell, "fell": self.fell,
                "abs_speed_error_m_s": self.speed_err, "abs_turn_rate_error_rad_s": self.turn_rate_err,
                "left_cell_or_fell": self.worst}


@dataclass
class RobustnessReport:
    """A library re-simulated under a suite: one result per condition, and what was run and how long it took,
    so a figure in the docs can be traced to its run."""

    library: str
    version: str
    sha256: str | None
    suite: str
    suite_path: str
    gaits: int
    cell: tuple[float, float]  # grid cell width: turn rate (rad/s), speed (m/s)
    conditions: list[ConditionResult]
    evaluations: int
    seconds: float
    workers: int
    table: list[str] | None = None  # the library's stored condition table (schema 1.2), as inspect prints it
    table_json: list[dict] | None = None  # the same, per condition (ConditionShift.to_dict)

    def to_dict(self) -> dict:
        """The report as JSON (`--json`)."""
        return {"library": self.library, "version": self.version, "sha256": self.sha256, "suite": self.suite,
                "suite_path": portable_path(self.suite_path) if self.suite_path else self.suite_path, "gaits": self.gaits,
                "cell_width": {"turn_rate": self.cell[0], "speed": self.cell[1]},
                "conditions": [c.to_dict() for c in self.conditions], "evaluations": self.evaluations,
                "seconds": round(self.seconds, 2), "workers": self.workers, "condition_table": self.table_json}

    def text(self) -> str:
        """The table `dyret library robustness` prints, units in the headers."""
        lines = [f"{self.library} {self.version}: {self.gaits} gaits under suite '{self.suite}' "
                 f"({len(self.conditions)} conditions); one cell = {self.cell[0]:g} rad/s x {self.cell[1]:g} m/s",
                 f"{'condition':<22} {'runs':>5} {'in 1 cell':>9} {'fell':>6}   |dspeed| m/s p50  p90"
                 f"    |dturn| rad/s p50  p90"]
        for c in self.conditions:
            def pc(d: dict) -> str:
                return "  ".join("    -" if v is None else f"{v:.4f}" for v in d.values())

            lines.append(f"{c.name:<22} {c.runs:>5} {100 * c.within_cell:>8.1f}% {100 * c.fell:>5.1f}%"
                         f"   {pc(c.speed_err):>20}    {pc(c.turn_rate_err):>20}")
        lines.append(f"{self.evaluations} evaluations in {self.seconds:.1f} s on {self.workers} worker(s)")
        if self.table:
            lines += ["", "the library's own condition table (recorded at export, not re-simulated here):",
                      *self.table]
        return "\n".join(lines)


def grid_cell(ranges: Mapping[str, tuple[float, float]], bins: Sequence[int]) -> tuple[float, float]:
    """One cell of a grid in each descriptor (turn rate, speed): the tolerance of "within one cell", for a
    library's grid and for a run's alike."""
    (tlo, thi), (slo, shi) = ranges["turn_rate"], ranges["speed"]
    return (thi - tlo) / bins[0], (shi - slo) / bins[1]


def label_cells(turn_rate: np.ndarray, speed: np.ndarray, dims: list[int],
                ranges: dict[str, tuple[float, float]]) -> np.ndarray:
    """The cell of each label on a grid, by the archive's own rule (pyribs' GridArchive.index_of: a 1e-6
    allowance for rounding, out-of-box labels in the edge cells), so a label lands where evolving on that
    grid would have put it."""
    idx = []
    for k, (name, x) in enumerate((("turn_rate", turn_rate), ("speed", speed))):
        lo, hi = ranges[name]
        i = ((dims[k] * (np.asarray(x, dtype=np.float64) - lo) + 1e-6) / (hi - lo)).astype(np.int64)
        idx.append(np.clip(i, 0, dims[k] - 1))
    return idx[0] * dims[1] + idx[1]


def cell_width(lib: PrimitiveLibrary) -> tuple[float, float]:
    """One grid cell in each descriptor (turn rate, speed), from the library's own grid."""
    return grid_cell(lib.descriptor_ranges, [int(d["bins"]) for d in lib.manifest["descriptors"]])


def within_cell(fallen: np.ndarray, turn_err: np.ndarray, speed_err: np.ndarray,
                cell: tuple[float, float]) -> np.ndarray:
    """The benchmark's verdict per run: upright, and |label error| at most one cell in each descriptor
    (inclusive, so a label near a cell edge is not lost for a tiny error). Certification applies the same."""
    return ~np.asarray(fallen, dtype=bool) & (turn_err <= cell[0]) & (speed_err <= cell[1])


def _percentiles(x: np.ndarray) -> dict[str, float | None]:
    if x.size == 0:
        return {f"p{q}": None for q in PERCENTILES}
    return {f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(x, PERCENTILES), strict=True)}


def score_condition(lib: PrimitiveLibrary, ids: list[str], cond: Condition, res: EvalResult) -> ConditionResult:
    """res: one row per (seed, gait), seed-major, gaits in `ids` order."""
    prims = [lib.by_id(i) for i in ids]
    k = len(cond.variations)
    turn = np.tile([p.turn_rate for p in prims], k)
    speed = np.tile([p.speed for p in prims], k)
    dt, ds = np.abs(res.turn_rate - turn), np.abs(res.speed - speed)
    fell = np.asarray(res.fallen, dtype=bool)
    within = within_cell(fell, dt, ds, cell_width(lib))
    bad = sorted({ids[j % len(ids)] for j in np.flatnonzero(~within)})
    vdict = cond.variations[0].to_dict()
    vdict.pop("seed", None)
    return ConditionResult(name=cond.name, variation=vdict, seeds=[v.seed for v in cond.variations],
                           runs=len(res), within_cell=float(within.mean()), fell=float(fell.mean()),
                           speed_err=_percentiles(ds[~fell]), turn_rate_err=_percentiles(dt[~fell]), worst=bad)


def evaluate_varied(cfg: EvalConfig, params: np.ndarray, variations: list[Variation], workers: int,
                    desc: str = "re-simulating") -> EvalResult:
    """One row per (params, variation) pair, each a single scenario (`evaluate_params` with variations,
    whatever robust settings `cfg` holds), on `workers` of the evaluator's processes, with a progress bar
    (`desc`) on a terminal. A row's result does not depend on its slice (docs/evaluation.md), so the split
    only balances the load."""
    from tqdm import tqdm

    from dyretkit.evaluate.workers import Evaluator

    with Evaluator(cfg, workers=workers) as ev, \
            tqdm(total=len(variations), desc=desc, unit="run", disable=None) as bar:
        return ev.evaluate_scenarios(params, variations, progress=bar.update)


def suite_rollouts(cfg: EvalConfig, params: np.ndarray, conditions: Sequence[Condition], workers: int | None,
                   desc: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every gait of `params` (n, 5, 12) under every run (seed) of every condition, in one batch: fell, turn
    rate and speed as (runs, n) arrays, runs in the conditions' order and each condition's seeds in theirs.
    What certification and the condition table both simulate."""
    params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
    n = len(params)
    variations = [v for cond in conditions for v in cond.variations]
    rows = np.concatenate([params] * len(variations))
    per_row = [v for v in variations for _ in range(n)]
    res = evaluate_varied(cfg, rows, per_row, worker_count(workers), desc=desc)
    k = len(variations)
    return (np.asarray(res.fallen, dtype=bool).reshape(k, n), np.asarray(res.turn_rate).reshape(k, n),
            np.asarray(res.speed).reshape(k, n))


def run_suite(lib: PrimitiveLibrary, suite: Suite, workers: int | None = None,
              limit: int | None = None) -> RobustnessReport:
    """Re-simulate a library's gaits (or a sample of `limit`) under every condition of a suite, all conditions
    in one batch so the workers stay busy, and score each against the labels."""
    workers = worker_count(workers)
    ids = sample_ids(lib, limit) if limit else [p.id for p in lib.primitives]
    params = np.stack([lib.by_id(i).params for i in ids])
    cfg = lib.evaluation_config()
    t0 = time.perf_counter()
    # every run of the suite in one batch: the workers stay busy across conditions
    rows_p: list[np.ndarray] = []
    rows_v: list[Variation] = []
    spans: list[tuple[int, int]] = []
    for cond in suite.conditions:
        start = len(rows_v)
        for v in cond.variations:
            rows_p.append(params)
            rows_v.extend([v] * len(ids))
        spans.append((start, len(rows_v)))
    res = evaluate_varied(cfg, np.concatenate(rows_p), rows_v, workers)
    seconds = time.perf_counter() - t0
    results = [score_condition(lib, ids, cond, _rows(res, a, b))
               for cond, (a, b) in zip(suite.conditions, spans, strict=True)]
    return RobustnessReport(library=lib.name, version=lib.version, sha256=lib.sha256, suite=suite.name,
                            suite_path=str(suite.path), gaits=len(ids), cell=cell_width(lib), conditions=results,
                            evaluations=len(rows_v), seconds=seconds, workers=workers)


def _rows(res: EvalResult, a: int, b: int) -> EvalResult:
    from dataclasses import fields

    return EvalResult(**{f.name: getattr(res, f.name)[a:b] for f in fields(EvalResult)})


def write_png(report: RobustnessReport, png: str | Path, lib: PrimitiveLibrary) -> Path:
    """Bars per condition: share within one cell, share fallen."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dyretkit.fsutil import atomic_path
    png = refuse_inside(lib, png)
    names = [c.name for c in report.conditions]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(6.4, 0.75 * len(names) + 2), 4.8), dpi=100)
    ax.bar(x - 0.2, [100 * c.within_cell for c in report.conditions], 0.4, label="within one cell of label")
    ax.bar(x + 0.2, [100 * c.fell for c in report.conditions], 0.4, label="fell", color="tab:red")
    ax.axhline(90, color="grey", lw=0.8, ls="--")
    ax.set_xticks(x, names, rotation=30, ha="right")
    ax.set_ylim(0, 112)
    ax.set_ylabel("% of runs")
    ax.set_title(f"{report.library} {report.version}: {report.gaits} gaits, suite '{report.suite}'")
    ax.legend(loc="upper right", ncol=2, fontsize="small")
    fig.tight_layout()
    with atomic_path(png, follow_links=True) as tmp:  # the user's --png: through their own symlink
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return png
