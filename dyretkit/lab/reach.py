"""`dyret bench reach [LIB]`: the command-space map of a library, and its corrected coverage and QD score.

A high-level controller asks for any (speed, turn rate); what it gets across the whole command space is the
figure that matters, not how many cells hold a gait (issue 27). The map holds each command of a grid over
the span the library reaches, in a seeded order, on the lockstep loopback robot (`compare.run_mode`, the
harness `dyret bench adaptation` uses), and scores what the robot did on the simulator's truth: a command
is reached when the mean over whole gait cycles of its hold, once settled, is within 0.03 m/s and 0.1 rad/s
of it, with no fall. Only the commands inside the library's reach count in the headline share: inside
the convex hull of the labels (speed, turn rate) of its gaits, since a command beyond every label asks
for a gait the library does not have (docs/reach.md). Beside it, for a library with a condition table, the
share inside the hull of the labels of the condition that matches the scenario (its name): what the table
says the library's gaits reach on that robot.

The corrected repertoire is Flageat & Cully's ("Uncertain Quality-Diversity", 2023, arXiv 2302.00463):
every gait is evaluated again with fresh scenario seeds by the library's own evaluation machinery, lands in
the cell of its library grid where its re-evaluated descriptor falls, one gait per cell (the fittest)
is kept, and the corrected QD score is the sum of the kept gaits' re-evaluated normalised fitness; the
corrected coverage is the share of cells kept. A library whose labels were lucky draws loses cells.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dyretkit.errors import UserError
from dyretkit.lab.compare import MODES, measured_settle_s, run_mode, warmed_up, warmup_script
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.runtime.script import Script, parse_script

if TYPE_CHECKING:  # scenario imports the physics engine: not for `dyret bench reach --help`
    from dyretkit.lab.scenario import Scenario

TOLERANCE = (0.03, 0.1)  # (m/s, rad/s): one cell of 3.0.0's 10 x 10 grid, issue 27's "within" figure
DEFAULT_GRID = (7, 7)  # (turn rate, speed), the order of `--grid` everywhere (cliargs.grid_dims)
DEFAULT_HOLD_S = 12.0
DEFAULT_WARMUP_S = 30.0
SPAN_STEP = (0.05, 0.1)  # a default span is rounded down to these (m/s, rad/s): ±0.2 x ±0.8 for 3.0.0
MAX_COMMANDS = 2500  # a 50 x 50 map of 12 s holds is already ~8 hours of simulated walking per mode


def default_span(library: PrimitiveLibrary) -> tuple[float, float]:
    """(speed, turn rate): the symmetric box the library's labels reach on both sides, rounded down to
    SPAN_STEP (so a span is a round number a person can compare across libraries). A library whose labels
    stay on one side of zero gets the smaller side's reach; one that never reaches a step gets the exact
    extreme."""
    d = library.descriptors()
    out = []
    for col, step in ((1, SPAN_STEP[0]), (0, SPAN_STEP[1])):
        x = d[:, col]
        reach = float(min(abs(x.min()), abs(x.max()))) if len(x) else 0.0
        if reach == 0.0:
            reach = float(np.abs(x).max()) if len(x) else 0.0
        rounded = math.floor(reach / step + 1e-9) * step
        out.append(round(rounded, 6) if rounded > 0 else reach)
    return out[0], out[1]


def command_grid(span: tuple[float, float], dims: tuple[int, int]) -> np.ndarray:
    """(n, 2) (speed, turn rate) commands: `dims` = (turn-rate points, speed points) evenly over ±span,
    speed-major (one row of the printed map per speed); a single point on an axis is 0."""
    def axis(half: float, n: int) -> np.ndarray:
        return np.zeros(1) if n == 1 else np.linspace(-half, half, n)

    speeds, turns = axis(span[0], dims[1]), axis(span[1], dims[0])
    return np.array([(v, w) for v in speeds for w in turns], dtype=np.float64).reshape(-1, 2)


def inside_reach(library: PrimitiveLibrary, commands: np.ndarray) -> np.ndarray:
    """Per command, whether it lies inside the library's reach: the convex hull of its gaits' labels in
    (speed, turn rate), boundary included. Fewer than three labels not on one line have no area: then a
    command is inside when it is within TOLERANCE of a label."""
    labels = np.array([[p.speed, p.turn_rate] for p in library.primitives], dtype=np.float64).reshape(-1, 2)
    return inside_hull(labels, commands)


def inside_hull(labels: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """Per command, whether it lies inside the convex hull of `labels` ((speed, turn rate) rows), boundary
    included; without an area (fewer than three labels, or all on one line), within TOLERANCE of a label."""
    labels = np.asarray(labels, dtype=np.float64).reshape(-1, 2)
    cmds = np.asarray(commands, dtype=np.float64).reshape(-1, 2)
    if len(labels) >= 3:
        from scipy.spatial import ConvexHull, QhullError

        scale = np.array(TOLERANCE)  # in tolerance units, so the allowance means the same on both axes
        try:
            hull = ConvexHull(labels / scale)
        except QhullError:
            hull = None
        if hull is not None:
            eq = hull.equations
            return np.all(cmds / scale @ eq[:, :2].T + eq[:, 2] <= 1e-9, axis=1)
    near = np.all(np.abs(cmds[:, None, :] - labels[None, :, :]) <= np.array(TOLERANCE) + 1e-12, axis=2)
    return near.any(axis=1) if len(labels) else np.zeros(len(cmds), dtype=bool)


def condition_reach(library: PrimitiveLibrary, scenario: str, commands: np.ndarray) -> tuple[str | None, np.ndarray | None]:
    """The condition of the library's table that matches `scenario` (the one of the same name: 4.0.0's table
    has a `low-friction` condition for the `low-friction` scenario, and a `nominal` one) and, per command,
    whether it lies inside the hull of that condition's labels: what the library's gaits reach on that
    robot, as far as its table knows. (None, None) when the library has no table or no such condition. A
    gait that fell in every run of the condition has no label there (NaN) and spans nothing."""
    names = library.condition_names() or ()
    if scenario not in names:
        return None, None
    labels = np.array([[p.conditions[scenario].speed, p.conditions[scenario].turn_rate]
                       for p in library.primitives if p.conditions is not None], dtype=np.float64).reshape(-1, 2)
    return scenario, inside_hull(labels[np.all(np.isfinite(labels), axis=1)], commands)


def hull_outline(library: PrimitiveLibrary) -> np.ndarray | None:
    """The reach's outline (speed, turn rate), closed, for the map; None when the labels span no area."""
    labels = np.array([[p.speed, p.turn_rate] for p in library.primitives], dtype=np.float64).reshape(-1, 2)
    if len(labels) < 3:
        return None
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(labels)
    except QhullError:
        return None
    pts = labels[hull.vertices]
    return np.vstack([pts, pts[:1]])


def command_order(n: int, seed: int) -> list[int]:
    """The order the map walks its n commands in, drawn from `seed`: a fixed order would let every
    command inherit the same predecessor's state (and adaptation the same history)."""
    return [int(i) for i in np.random.default_rng(seed).permutation(n)]


def map_script(commands: np.ndarray, order: Sequence[int], hold_s: float) -> Script:
    """The commands in `order`, each held `hold_s`, labelled by their grid index (`c12`) so a segment of the
    report is matched to its command whatever the order."""
    return parse_script({"end": hold_s * len(order), "commands": [
        {"t": hold_s * k, "speed": float(commands[i, 0]), "turn_rate": float(commands[i, 1]), "label": f"c{i}"}
        for k, i in enumerate(order)]})


def seeded(scenario: Scenario, seed: int) -> Scenario:
    """The scenario with its start-pose noise drawn from `seed` (nothing changes where it has none)."""
    if scenario.is_nominal:
        return scenario
    return replace(scenario, variation=replace(scenario.variation, seed=int(seed)))


def walk_map(library: PrimitiveLibrary, commands: np.ndarray, mode: str, scenario: Scenario | None = None,
             hold_s: float = DEFAULT_HOLD_S, warmup_s: float = DEFAULT_WARMUP_S, seed: int = 0) -> dict:
    """One mode on one scenario: the commands in an order drawn from `seed`, each held `hold_s`, in one run
    (adaptation learns along the way, after a `warmup_s` warm-up it starts from; open and closed loop keep
    nothing between commands). Per command (grid order) what was achieved on the simulator's truth, whether
    it was reached and whether the robot fell; a fall ends the run and leaves the rest unwalked (None)."""
    from dyretkit.lab.scenario import NOMINAL
    from dyretkit.runtime import RuntimeConfig
    from dyretkit.runtime.setpoints import library_period_s

    if mode not in MODES:
        raise UserError(f"mode {mode!r}: choose from {', '.join(MODES)}")
    sc = seeded(scenario or NOMINAL, seed)
    t0 = time.perf_counter()
    learned, warm_falls = (warmed_up(library, sc, warmup_script(warmup_s))
                           if mode == "adapt" and warmup_s > 0 else (None, 0))
    order = command_order(len(commands), seed)
    period = library_period_s(library.primitives)  # the runtime's own gait cycle
    cfg = RuntimeConfig()
    settle = measured_settle_s(hold_s, period, cfg.blend_s + period)
    report = run_mode(library, map_script(commands, order, hold_s), mode, sc, learned, settle_s=settle)
    by_label = {s["label"]: s for s in report["segments"]}
    achieved: list[list[float] | None] = []
    reached, fell = [], []
    for i, cmd in enumerate(np.asarray(commands)):
        a, ok, f = hold_result(by_label.get(f"c{i}"), cmd)
        achieved.append(a)
        reached.append(ok)
        fell.append(f)
    guard = report.get("tip_guard") or {}
    return {"achieved": achieved, "reached": reached, "fell": fell, "falls": int(report["falls"]),
            "guard_trips": int(guard.get("trips", 0)), "tripped_on": list(guard.get("tripped_on", [])),
            "turn_cap": guard.get("turn_cap"),
            "warmup_falls": int(warm_falls), "walked": sum(a is not None for a in achieved),
            "order": order, "settle_s": settle, "gait_period_s": period,
            "seconds": time.perf_counter() - t0}


def hold_result(segment: dict | None, command: Sequence[float] | np.ndarray) -> tuple[list[float] | None, bool, bool]:
    """One hold scored as the map scores it: (achieved (speed, turn rate) or None when the hold was not
    walked or too short to measure, reached, fell). Reached: within TOLERANCE of `command` (speed, turn
    rate) on each axis, with no fall during the hold. The one definition every reach study shares."""
    if segment is None:
        return None, False, False
    a = (segment["achieved_speed"], segment["achieved_turn_rate"])
    measured = all(x == x for x in a)  # NaN: a segment too short to measure
    fell = bool(segment["falls"])
    ok = (measured and not fell and abs(a[0] - command[0]) <= TOLERANCE[0] + 1e-12
          and abs(a[1] - command[1]) <= TOLERANCE[1] + 1e-12)
    return ([float(a[0]), float(a[1])] if measured else None), bool(ok), fell


def shares(result: dict, inside: Sequence[bool] | np.ndarray) -> dict:
    """The map's figures: the share reached of the commands inside the reach (the headline) and of all."""
    r = np.asarray(result["reached"], dtype=bool)
    ins = np.asarray(inside, dtype=bool)
    return {"reached_inside": int((r & ins).sum()), "inside": int(ins.sum()),
            "share_inside": float((r & ins).sum() / ins.sum()) if ins.any() else None,
            "reached_all": int(r.sum()), "share_all": float(r.mean()) if len(r) else None}


def condition_shares(result: dict, condition: str | None, inside: Sequence[bool] | np.ndarray | None) -> dict:
    """The second share beside the headline: of the commands inside the hull of the scenario's matching
    condition's labels (`condition_reach`), how many were reached; None where no condition matches."""
    if condition is None or inside is None:
        return {"condition_hull": None}
    s = shares(result, inside)
    return {"condition_hull": {"condition": condition, "reached_inside": s["reached_inside"],
                               "inside": s["inside"], "share_inside": s["share_inside"]}}


def corrected_qd(library: PrimitiveLibrary, runs: int | None = None, seed: int = 0,
                 workers: int | None = None) -> dict:
    """Flageat & Cully's corrected repertoire of a library: every gait evaluated again by the library's own
    robust evaluation over `runs` scenarios drawn from a fresh scenario seed (default: as many scenarios as
    its labels rest on), re-binned on the library's grid by the re-evaluated descriptor, the fittest per
    cell kept. Fallen gaits keep no cell."""
    from dyretkit.evaluate.workers import Evaluator
    from dyretkit.library.report import grid_dims
    from dyretkit.library.robustness import label_cells
    from dyretkit.procutil import worker_count

    dims = grid_dims(library)
    cells_total = dims[0] * dims[1]
    cfg = library.evaluation_config()
    k = int(runs) if runs is not None else max(1, cfg.scenarios)
    # a fresh seed: never the one the labels were drawn with, whatever --seed is
    fresh = (int(cfg.scenario_seed) + 1 + int(seed)) % (2 ** 63)
    fresh = fresh if fresh != cfg.scenario_seed else fresh + 1
    re_cfg = replace(cfg, scenarios=k, label_scenarios=min(cfg.label_scenarios, k), scenario_seed=fresh)
    params = np.stack([p.params for p in library.primitives])
    t0 = time.perf_counter()
    with Evaluator(re_cfg, workers=worker_count(workers)) as ev:
        res = ev.evaluate(params)
    seconds = time.perf_counter() - t0
    up = ~np.asarray(res.fallen, dtype=bool)
    ranges = library.descriptor_ranges
    own = label_cells(np.array([p.turn_rate for p in library.primitives]),
                      np.array([p.speed for p in library.primitives]), list(dims), ranges)
    now = label_cells(res.turn_rate, res.speed, list(dims), ranges)
    nf = np.asarray(res.normalized_fitness, dtype=np.float64)
    best: dict[int, float] = {}
    for c, f in zip(now[up], nf[up], strict=True):
        best[int(c)] = max(best.get(int(c), -math.inf), float(f))
    stored = float(sum(p.normalized_fitness for p in library.primitives))
    return {"runs_per_gait": k, "scenario_seed": fresh, "gaits": len(params), "cells": cells_total,
            "grid": list(dims), "fell": int((~up).sum()), "stayed_in_cell": int((up & (now == own)).sum()),
            "coverage": len(library.primitives) / cells_total, "qd_score": stored,
            "corrected_coverage": len(best) / cells_total, "corrected_qd_score": float(sum(best.values())),
            "seconds": seconds}


def reach_benchmark(library: PrimitiveLibrary, scenarios: Sequence[str], modes: Sequence[str] = MODES,
                    dims: tuple[int, int] = DEFAULT_GRID, span: tuple[float, float] | None = None,
                    hold_s: float = DEFAULT_HOLD_S, warmup_s: float = DEFAULT_WARMUP_S, seed: int = 0,
                    commands: np.ndarray | None = None, qd_runs: int | None = None, qd: bool = True,
                    log: Callable[[str], None] | None = None) -> dict:
    """The map per scenario and mode, and (with `qd`) the corrected repertoire, as one JSON-able document.
    Every scenario name is checked before any walking. Lockstep: the same arguments give the same numbers."""
    from dyretkit.lab.scenario import load_scenario

    loaded = [load_scenario(n) for n in scenarios]
    span = span if span is not None else default_span(library)
    cmds = command_grid(span, dims) if commands is None else np.asarray(commands, dtype=np.float64).reshape(-1, 2)
    inside = inside_reach(library, cmds)
    out: dict = {"library": {"name": library.name, "version": library.version,
                             "primitives": len(library.primitives)},
                 "grid": list(dims) if commands is None else None, "span": {"speed": span[0], "turn_rate": span[1]},
                 "hold_s": hold_s, "warmup_s": warmup_s, "seed": seed,
                 "tolerance": {"speed": TOLERANCE[0], "turn_rate": TOLERANCE[1]},
                 "reach": "inside the convex hull of the library's labels (speed, turn rate)",
                 "commands": cmds.tolist(), "inside": inside.tolist(), "condition_reach": {}, "scenarios": {}}
    for name, sc in zip(scenarios, loaded, strict=True):
        cond, cond_inside = condition_reach(library, sc.name, cmds)
        out["condition_reach"][name] = {"condition": cond,
                                        "inside": None if cond_inside is None else cond_inside.tolist()}
        per = {}
        for m in modes:
            r = walk_map(library, cmds, m, sc, hold_s, warmup_s, seed)
            r.update(shares(r, inside))
            r.update(condition_shares(r, cond, cond_inside))
            per[m] = r
            if log is not None:
                sh = r["share_inside"]
                log(f"{name} {m}: {r['reached_inside']}/{r['inside']} inside reach reached "
                    f"({'-' if sh is None else f'{100 * sh:.0f} %'}; {_condition_cell(r)} inside the "
                    f"condition's hull), falls {r['falls'] + r['warmup_falls']}, {r['seconds']:.0f} s")
        out["scenarios"][name] = per
    if qd:
        out["qd"] = corrected_qd(library, qd_runs, seed)
        if log is not None:
            q = out["qd"]
            log(f"corrected repertoire: coverage {q['coverage']:.3f} -> {q['corrected_coverage']:.3f}, QD score "
                f"{q['qd_score']:.2f} -> {q['corrected_qd_score']:.2f}, {q['seconds']:.0f} s")
    return out


def format_text(doc: dict) -> str:
    """The table `dyret bench reach` prints: per scenario and mode, the share reached inside the reach."""
    lib = doc["library"]
    sp = doc["span"]
    grid = "x".join(str(x) for x in doc["grid"]) if doc["grid"] else f"{len(doc['commands'])} commands"
    lines = [f"{lib['name']} {lib['version']} ({lib['primitives']} gaits): {grid} over ±{sp['speed']:g} m/s x "
             f"±{sp['turn_rate']:g} rad/s, held {doc['hold_s']:g} s, warm-up {doc['warmup_s']:g} s, seed {doc['seed']}; "
             f"{sum(doc['inside'])} of {len(doc['inside'])} commands inside the reach (label hull)",
             f"reached = within {doc['tolerance']['speed']:g} m/s and {doc['tolerance']['turn_rate']:g} rad/s, "
             "simulator truth, whole gait cycles after settling",
             "condition hull = the share inside the hull of the scenario's matching condition's labels (the "
             "library's condition table), beside the headline",
             "| scenario | mode | inside reach reached | share | condition hull | all commands | falls | walked | seconds |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, per in doc["scenarios"].items():
        for m, r in per.items():
            sh = "-" if r["share_inside"] is None else f"{100 * r['share_inside']:.0f} %"
            lines.append(f"| {name} | {m} | {r['reached_inside']}/{r['inside']} | {sh} | {_condition_cell(r)} | "
                         f"{r['reached_all']}/{len(r['reached'])} | {r['falls'] + r['warmup_falls']} | {r['walked']} | "
                         f"{r['seconds']:.0f} |")
    q = doc.get("qd")
    if q:
        lines.append(f"corrected repertoire ({q['runs_per_gait']} fresh scenarios per gait, seed {q['scenario_seed']}): "
                     f"coverage {q['coverage']:.3f} -> {q['corrected_coverage']:.3f} of {q['cells']} cells, QD score "
                     f"{q['qd_score']:.2f} -> {q['corrected_qd_score']:.2f}; {q['stayed_in_cell']}/{q['gaits']} "
                     f"gaits stayed in their cell, {q['fell']} fell")
    return "\n".join(lines)


def _condition_cell(r: dict) -> str:
    """One mode's condition-hull share as the table prints it: `38/41 (93 %, low-friction)`, or `-` when no
    condition of the library's table matches the scenario (or the map predates the figure)."""
    c = r.get("condition_hull")
    if not c:
        return "-"
    sh = "-" if c["share_inside"] is None else f"{100 * c['share_inside']:.0f} %"
    return f"{c['reached_inside']}/{c['inside']} ({sh}, {c['condition']})"


def draw_map(doc: dict, png: str | Path, library: PrimitiveLibrary | None = None) -> Path:
    """The map a person reads at a glance: one panel per (scenario, mode); each command a dot, an arrow to
    what was achieved, green when reached, red when missed inside the reach, grey outside it, a cross
    where the robot fell or never got to it; the reach's outline and the tolerance box around each dot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from dyretkit.fsutil import atomic_path

    cmds = np.asarray(doc["commands"], dtype=np.float64).reshape(-1, 2)
    inside = np.asarray(doc["inside"], dtype=bool)
    rows = list(doc["scenarios"].items())
    ncol = max((len(per) for _, per in rows), default=1)
    fig, axes = plt.subplots(max(1, len(rows)), ncol, figsize=(3.4 * ncol, 3.2 * max(1, len(rows))), dpi=80,
                             squeeze=False, sharex=True, sharey=True)
    outline = hull_outline(library) if library is not None else None
    tol = doc["tolerance"]
    for ri, (name, per) in enumerate(rows):
        for ci, (mode, r) in enumerate(per.items()):
            ax = axes[ri][ci]
            if outline is not None:
                ax.plot(outline[:, 1], outline[:, 0], color="0.6", lw=0.8, ls="--")
            for i, (v, w) in enumerate(cmds):
                colour = "tab:green" if r["reached"][i] else "tab:red" if inside[i] else "0.6"
                ax.add_patch(Rectangle((w - tol["turn_rate"], v - tol["speed"]), 2 * tol["turn_rate"],
                                       2 * tol["speed"], fill=False, ec=colour, lw=0.4, alpha=0.6))
                a = r["achieved"][i]
                if a is None or r["fell"][i]:
                    ax.plot(w, v, "x", color="black", ms=5)
                    continue
                ax.plot(w, v, "o", color=colour, ms=3)
                ax.annotate("", xy=(a[1], a[0]), xytext=(w, v),
                            arrowprops={"arrowstyle": "->", "color": colour, "lw": 0.9})
            sh = r["share_inside"]
            ax.set_title(f"{name}, {mode}: {'-' if sh is None else f'{100 * sh:.0f} %'}", fontsize=9)
            if ri == len(rows) - 1:
                ax.set_xlabel("turn rate (rad/s)")
            if ci == 0:
                ax.set_ylabel("speed (m/s)")
        for ci in range(len(per), ncol):
            axes[ri][ci].axis("off")
    lib = doc["library"]
    fig.suptitle(f"{lib['name']} {lib['version']}: command -> achieved (green reached, red missed inside the "
                 "reach, grey outside, x fell)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / fig.get_figheight()))  # room for the title over the panels
    with atomic_path(png, follow_links=True) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(png)


RESULT_KEYS = {"achieved", "reached", "fell", "falls", "warmup_falls", "walked", "reached_inside", "inside",
               "share_inside", "reached_all", "share_all", "seconds"}  # one mode's figures, as walk_map and shares give them


def merge(docs: Sequence[dict]) -> dict:
    """One map from maps of the same library, grid, span, holds and seed measured in separate processes
    (one per mode, say, to use both cores): their scenarios' modes joined, the corrected repertoire of the
    one that has it. Maps of different settings are refused: their shares would not be comparable."""
    if not docs:
        raise UserError("merge: no maps given")
    keys = ("library", "grid", "span", "hold_s", "warmup_s", "seed", "tolerance", "commands", "inside")
    out: dict = {k: docs[0].get(k) for k in keys}
    out["reach"] = docs[0].get("reach")
    scenarios: dict[str, dict] = {}
    conditions: dict[str, dict] = {}
    for i, d in enumerate(docs):
        if not isinstance(d, dict) or not isinstance(d.get("scenarios"), dict):
            raise UserError(f"merge: map {i + 1} is not a `dyret bench reach --json` document")
        differ = [k for k in keys if d.get(k) != out[k]]
        if differ:
            raise UserError(f"merge: map {i + 1} differs from the first in {', '.join(differ)}")
        for name, per in d["scenarios"].items():
            n = len(out["commands"] or [])
            for m, r in (per.items() if isinstance(per, dict) else [("?", None)]):
                if not (isinstance(r, dict) and set(r) >= RESULT_KEYS
                        and all(isinstance(r[k], list) and len(r[k]) == n for k in ("reached", "achieved", "fell"))):
                    raise UserError(f"merge: map {i + 1}: {name} {m} is not a map result of {n} commands")
            have = scenarios.setdefault(name, {})
            twice = sorted(set(have) & set(per))
            if twice:
                raise UserError(f"merge: {name} {twice[0]} is in two maps")
            have.update(per)
        for name, c in (d.get("condition_reach") or {}).items():  # maps before the figure have none
            if conditions.setdefault(name, c) != c:
                raise UserError(f"merge: map {i + 1}: {name}'s condition hull differs from another map's")
        if d.get("qd") is not None:
            if out.get("qd") is not None:
                raise UserError("merge: two maps carry a corrected repertoire")
            out["qd"] = d["qd"]
    order = {m: k for k, m in enumerate(MODES)}
    if conditions:
        out["condition_reach"] = conditions
    out["scenarios"] = {n: dict(sorted(per.items(), key=lambda kv: order.get(kv[0], len(order))))
                        for n, per in scenarios.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    """`python -m dyretkit.lab.reach MAP.json... [--png OUT] [--json]`: maps measured in separate processes
    printed (and drawn) as one; a bad file is one line and exit 2."""
    import argparse
    import json
    import sys

    from dyretkit.fsutil import PNG_MAGIC, check_output
    from dyretkit.library.loader import load_library
    from dyretkit.userdata import read_json

    ap = argparse.ArgumentParser(prog="python -m dyretkit.lab.reach", description=main.__doc__)
    ap.add_argument("maps", nargs="+", type=Path, help="`dyret bench reach --json` outputs")
    ap.add_argument("--library", default=None, help="the library directory, for the reach's outline on the PNG")
    ap.add_argument("--png", type=Path, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        if a.png is not None:
            check_output(a.png, "PNG figure", PNG_MAGIC)
        doc = merge([read_json(p, "reach map") for p in a.maps])
        if a.png is not None:
            draw_map(doc, a.png, load_library(a.library) if a.library else None)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(doc, indent=1) if a.json else format_text(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
