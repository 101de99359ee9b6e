"""What a person asks of a library: a summary, a heatmap of the behaviour grid, the difference between
two versions, and whether its recorded descriptors still come out of the simulator."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path
from dyretkit.heatmap import draw_fitness_grid
from dyretkit.library import format as fmt
from dyretkit.library.conditions import library_conditions, table_lines
from dyretkit.library.location import refuse_inside
from dyretkit.library.primitive import PrimitiveLibrary, sample_ids
from dyretkit.robot import model_hash
from dyretkit.userdata import printable, shown


def grid_dims(lib: PrimitiveLibrary) -> tuple[int, int]:
    """Cells along turn rate and speed of a loaded library's grid (`PrimitiveLibrary.grid_dims`; a loaded
    library always has one)."""
    dims = lib.grid_dims
    if dims is None:
        raise UserError(f"library {lib.name} {lib.version}: its manifest names no grid")
    return dims


def coverage(lib: PrimitiveLibrary) -> float:
    """Share of the archive grid's cells that hold a primitive: the library's repertoire size on the paper's
    scale."""
    nx, ny = grid_dims(lib)
    return len(lib.primitives) / (nx * ny)


def _cell_xy(lib: PrimitiveLibrary) -> tuple[np.ndarray, np.ndarray]:
    """Grid coordinates of every primitive: from its cell, or binned from its descriptors if unknown."""
    nx, ny = grid_dims(lib)
    (xlo, xhi), (ylo, yhi) = lib.descriptor_ranges["turn_rate"], lib.descriptor_ranges["speed"]
    cells = np.array([p.cell for p in lib.primitives], dtype=np.int64)
    desc = lib.descriptors()
    bx = np.clip(np.floor((desc[:, 0] - xlo) / (xhi - xlo) * nx), 0, nx - 1).astype(np.int64)
    by = np.clip(np.floor((desc[:, 1] - ylo) / (yhi - ylo) * ny), 0, ny - 1).astype(np.int64)
    ix = np.where(cells >= 0, cells // ny, bx)
    iy = np.where(cells >= 0, cells % ny, by)
    return ix, iy


def selection_summary(sel: dict) -> str:
    """What export left out and why, from the manifest's `selection` (its optional 1.1 keys where present):
    the one wording `dyret export` prints and `dyret library inspect` shows."""
    parts = [f"{sel['excluded_fallen']} fell", f"{sel['excluded_below_min']} below min normalised fitness "
             f"{sel['min_normalized_fitness']:g}", f"{sel['excluded_outside_limits']} outside joint limits"]
    if "excluded_unreliable" in sel:
        parts.append(f"{sel['excluded_unreliable']} beyond {sel['max_spread_cells']:g} cells of spread or fell in a "
                     "scenario")
    if "excluded_overspeed" in sel:
        parts.append(f"{sel['excluded_overspeed']} beyond a servo's no-load speed")
    if "excluded_uncertified" in sel:
        what = "fell" if sel.get("certification_rule") == "upright" else "left a cell or fell"
        parts.append(f"{sel['excluded_uncertified']} {what} under certification suite "
                     f"'{shown(sel.get('certification_suite'))}'")
    text = f"{sel['archive_elites']} elites: " + ", ".join(parts)
    if "fallback_depth" in sel:
        text += (f"; {sel['fallback_exported']} empty cells refilled by earlier elites ({sel['fallback_candidates']} "
                 f"tried, up to {sel['fallback_depth']} per cell)")
    if "run_grid_dims" in sel:
        text += (f"; one per cell of a grid other than the run's {shown(sel['run_grid_dims'])}: "
                 f"{shown(sel.get('merged_in_cell'))} left out for a gait nearer their cell's centre")
    return text


def summary(lib: PrimitiveLibrary) -> str:
    """The text `dyret library inspect` prints: provenance, model match, grid, layouts, descriptor box and
    fitness, each line made safe to print since the manifest is a file anyone could have written."""
    m = lib.manifest
    nx, ny = grid_dims(lib)
    desc = lib.descriptors()
    nf = np.array([p.normalized_fitness for p in lib.primitives])
    in_use = model_hash()
    match = "matches the model in use" if lib.model_hash == in_use else f"DIFFERS from the model in use {in_use[:12]}…"
    layouts: dict[str, int] = {}
    for p in lib.primitives:
        layouts[p.layout] = layouts.get(p.layout, 0) + 1
    sel = m["selection"]
    run = m["provenance"]["run"]
    (xlo, xhi), (ylo, yhi) = lib.descriptor_ranges["turn_rate"], lib.descriptor_ranges["speed"]
    lines = [
        f"library     {lib.name} {lib.version}  (schema {m['schema_version']}, dyretkit "
        f"{m['library']['toolkit_version']}, created {m['library']['created_utc']})",
        f"path        {lib.path}",
        f"content     sha256 {lib.sha256}",
        f"model       {m['model']['name']} {str(lib.model_hash)[:12]}… ({match}); femur +{m['model']['femur_mm']:g} mm, "
        f"tibia +{m['model']['tibia_mm']:g} mm",
        f"primitives  {len(lib.primitives)} in a {nx} x {ny} grid: coverage {100 * coverage(lib):.1f} %",
        f"layouts     {', '.join(f'{k} {v}' for k, v in sorted(layouts.items()))}",
        f"turn rate   {desc[:, 0].min():+.3f} .. {desc[:, 0].max():+.3f} rad/s  (grid {xlo:g} .. {xhi:g})",
        f"speed       {desc[:, 1].min():+.3f} .. {desc[:, 1].max():+.3f} m/s    (grid {ylo:g} .. {yhi:g})",
        f"norm. fit.  min {nf.min():.3f}  median {np.median(nf):.3f}  mean {nf.mean():.3f}  max {nf.max():.3f}",
        f"spread      {spread_summary(lib)}",
        *table_lines(lib),
        f"selection   {selection_summary(sel)}",
        f"run         config {shown(run.get('config_name'))}, seed {shown(run.get('seed'))}, "
        f"{shown(run.get('evaluations_done'))} evaluations, complete {shown(run.get('complete'))}, "
        f"git {shown(run.get('git_commit'), 12)}",
        "commands",
        *(f"  {c}" for c in m["provenance"]["commands"]),
    ]
    # Everything above but the numbers comes from a file anyone could have written: no line may carry
    # a terminal escape (a forged "OK", a cleared screen) or run on for megabytes.
    return "\n".join(printable(line, 1000) for line in lines)


def spread_summary(lib: PrimitiveLibrary) -> str:
    """One line on how reliably the gaits deliver their labels across scenarios, or why that is unknown: the
    first thing to read before trusting a library off the nominal model."""
    sp = lib.spreads()
    if sp is None:
        return "unknown (no scenario statistics: a schema 1.0 library or a single-scenario run)"
    sc = sorted({s.scenarios for s in sp})
    fr = np.array([s.fall_rate for s in sp])
    ss = np.array([s.speed_std for s in sp])
    ts = np.array([s.turn_rate_std for s in sp])
    return (f"{'/'.join(map(str, sc))} scenarios; median std speed {np.median(ss):.4f} m/s, turn rate "
            f"{np.median(ts):.4f} rad/s; fall rate median {np.median(fr):.3f}, max {fr.max():.3f}, "
            f"{int((fr > 0).sum())} gaits fell in some scenario")


def write_heatmap(lib: PrimitiveLibrary, png: str | Path) -> Path:
    """Normalised fitness over the behaviour grid (turn rate x, speed y); empty cells blank."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    png = refuse_inside(lib, png)
    nx, ny = grid_dims(lib)
    grid = np.full((nx, ny), np.nan)
    ix, iy = _cell_xy(lib)
    grid[ix, iy] = [p.normalized_fitness for p in lib.primitives]
    fig, ax = plt.subplots(figsize=(6.4, 5.0), dpi=100)
    # no fallen cells: export leaves fallen gaits out of a library
    im = draw_fitness_grid(ax, grid, lib.descriptor_ranges["turn_rate"], lib.descriptor_ranges["speed"],
                           points=lib.descriptors())
    fig.colorbar(im, ax=ax, label="normalised fitness")
    ax.set_title(f"{lib.name} {lib.version}: {len(lib.primitives)} primitives, "
                 f"coverage {100 * coverage(lib):.1f} %")
    fig.tight_layout()
    with atomic_path(png, follow_links=True) as tmp:  # the user's --png: through their own symlink
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return png


@dataclass
class LibraryDiff:
    """What changed between two versions of a library (`dyret library diff`): ids added, removed and changed,
    coverage before and after, and whether grid and model are the same, so an update can be reviewed before
    a robot loads it."""

    added: list[str]
    removed: list[str]
    changed: list[str]
    unchanged: int
    coverage_a: float
    coverage_b: float
    same_grid: bool
    same_model: bool
    details: dict[str, str] = field(default_factory=dict)

    def text(self, a: PrimitiveLibrary, b: PrimitiveLibrary) -> str:
        """The diff as the lines `dyret library diff` prints."""
        def ids(xs: list[str]) -> str:
            return " ".join(xs) if xs else "-"

        lines = [f"A  {a.name} {a.version}  {len(a.primitives)} primitives  ({a.path})",
                 f"B  {b.name} {b.version}  {len(b.primitives)} primitives  ({b.path})"]
        if not self.same_grid:  # ids name cells: across grids the same id is another niche
            (ta, sa), (tb, sb) = grid_dims(a), grid_dims(b)
            lines.append(f"grids differ ({ta}x{sa} -> {tb}x{sb}): an id names a cell of its own library's grid, so "
                         "the same id in both is not the same behaviour niche")
        lines += [f"added ({len(self.added)}): {ids(self.added)}",
                 f"removed ({len(self.removed)}): {ids(self.removed)}",
                 f"changed ({len(self.changed)}): {ids(self.changed)}"]
        lines += [f"  {pid}: {self.details[pid]}" for pid in self.changed]
        lines.append(f"unchanged: {self.unchanged}")
        delta = 100 * (self.coverage_b - self.coverage_a)
        lines.append(f"coverage: {100 * self.coverage_a:.1f} % -> {100 * self.coverage_b:.1f} % ({delta:+.1f} points)"
                     + ("" if self.same_grid else "  [grids differ: cells are not comparable]"))
        if not self.same_model:
            lines.append("model: the two libraries were exported for different models")
        return "\n".join(lines)


def diff(a: PrimitiveLibrary, b: PrimitiveLibrary) -> LibraryDiff:
    """By id (the archive cell): a changed primitive is a different gait, or different recorded results,
    under the same id."""
    pa = {p.id: p for p in a.primitives}
    pb = {p.id: p for p in b.primitives}
    changed, details = [], {}
    for pid in sorted(set(pa) & set(pb)):
        x, y = pa[pid], pb[pid]
        what = []
        if not np.array_equal(x.params, y.params):
            what.append("gait parameters")
        if (x.turn_rate, x.speed) != (y.turn_rate, y.speed):
            what.append(f"descriptors ({x.turn_rate:+.3f}, {x.speed:+.3f}) -> ({y.turn_rate:+.3f}, {y.speed:+.3f})")
        if x.normalized_fitness != y.normalized_fitness or x.fitness != y.fitness:
            what.append(f"normalised fitness {x.normalized_fitness:.3f} -> {y.normalized_fitness:.3f}")
        if x.layout != y.layout:
            what.append(f"layout {x.layout} -> {y.layout}")
        if x.spread != y.spread:
            before = "unknown" if x.spread is None else "known"
            after = "unknown" if y.spread is None else ("known" if x.spread is None else "changed")
            what.append(f"spread {before} -> {after}")
        if x.conditions != y.conditions:
            before = "none" if x.conditions is None else "known"
            after = "none" if y.conditions is None else ("known" if x.conditions is None else "changed")
            what.append(f"condition table {before} -> {after}")
        if what:
            changed.append(pid)
            details[pid] = "; ".join(what)
    common = len(set(pa) & set(pb))
    return LibraryDiff(
        added=sorted(set(pb) - set(pa)), removed=sorted(set(pa) - set(pb)), changed=changed,
        unchanged=common - len(changed), coverage_a=coverage(a), coverage_b=coverage(b),
        same_grid=(grid_dims(a) == grid_dims(b) and a.descriptor_ranges == b.descriptor_ranges),
        same_model=a.model_hash == b.model_hash, details=details)


@dataclass
class Resimulation:
    """The deviation between a library's recorded labels and a fresh simulation of its gaits, per quantity,
    with the worst gait of each, and the gaits that fell: the evidence that a library still means what it
    says."""

    ids: list[str]
    max_dev: dict[str, float]  # largest |recorded - re-simulated| per quantity
    worst: dict[str, str]  # id of the primitive with that deviation
    fell: list[str]

    def ok(self, tolerance: float) -> bool:
        """Whether every label re-simulates within `tolerance` and nothing fell."""
        return not self.fell and all(v <= tolerance for v in self.max_dev.values())


def resimulate(lib: PrimitiveLibrary, n: int = 40, workers: int = 1) -> Resimulation:
    """Evaluate a sample again with the library's own evaluation settings and compare; a library with a
    condition table (schema 1.2) has each sampled gait run under its conditions again too, from the
    manifest's variations, every entry compared (`conditions.speed`, ...)."""
    from dyretkit.evaluate import Evaluator

    ids = sample_ids(lib, n)
    prims = [lib.by_id(i) for i in ids]
    cfg = lib.evaluation_config()
    conditions = library_conditions(lib)  # before anything runs: a condition it cannot simulate is refused
    from tqdm import tqdm

    from dyretkit.evaluate.result import EvalResult

    params = np.stack([p.params for p in prims])
    batches = np.array_split(np.arange(len(prims)), max(1, len(prims) // 8))
    parts = []
    with Evaluator(cfg, workers=workers) as ev:  # a genome's result does not depend on its batch
        for b in tqdm(batches, desc="re-simulating", unit="batch", disable=None):
            parts.append(ev.evaluate(params[b]))
    res = parts[0] if len(parts) == 1 else EvalResult.concat(parts)
    recorded = {q: np.array([getattr(p, q) for p in prims]) for q in ("turn_rate", "speed", "fitness",
                                                                      "normalized_fitness")}
    simulated = {q: np.asarray(getattr(res, q)) for q in recorded}
    if lib.has_spread:  # the scenario statistics come out of the same (robust) evaluation: compare them too
        for q in fmt.SPREAD_STATS:
            recorded[q] = np.array([getattr(p.spread, q) for p in prims], dtype=np.float64)
            simulated[q] = np.asarray(getattr(res, q), dtype=np.float64)
    if conditions is not None:  # the table, re-simulated the way export made it, compared entry by entry
        from dyretkit.library.conditions import condition_labels

        again = condition_labels(cfg, params, conditions, workers, desc="re-simulating conditions")
        names = [c.name for c in conditions]
        for q in fmt.CONDITION_STATS:
            recorded[f"conditions.{q}"] = np.array([[getattr(p.conditions[c], q) for c in names] for p in prims
                                                    if p.conditions is not None], dtype=np.float64).reshape(len(prims), -1)
            simulated[f"conditions.{q}"] = np.array([[getattr(a[c], q) for c in names] for a in again],
                                                    dtype=np.float64).reshape(len(prims), -1)
    max_dev, worst = {}, {}
    for q in recorded:
        dev = np.abs(recorded[q] - simulated[q]).reshape(len(ids), -1).max(axis=1)
        k = int(np.argmax(dev))
        max_dev[q], worst[q] = float(dev[k]), ids[k]
    return Resimulation(ids=ids, max_dev=max_dev, worst=worst, fell=[i for i, f in zip(ids, res.fallen, strict=True) if f])
