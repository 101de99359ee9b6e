"""Experiment configs of `dyret evolve` (YAML in sim/): what is searched, how, and for how long.

Validated on load so that a typo fails in the first second with the file and key named, not an hour into a
run. docs/evolve.md lists every key.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

from dyretkit.errors import UserError
from dyretkit.evaluate.config import EvalConfig
from dyretkit.gait import Layout, builtin_layout
from dyretkit.gait.layout import layout_from_spec
from dyretkit.resources import resource_dir
from dyretkit.schema import OMIT, Custom, Field, ListOf, MapOf, Maybe, Number, Record, Text, Where
from dyretkit.userdata import did_you_mean, finite_float, read_yaml, shown

SIM_DIR = resource_dir("sim")
PAPER_CONFIGS = ("simple", "medium", "complex", "incremental", "incremental2", "incremental3")
CONFIG_NAMES = (*PAPER_CONFIGS, "quick", "robust")  # robust: the shipped library's run (docs/robustness.md)
BUILTIN_LAYOUTS = ("simple", "medium", "complex")


@dataclass(frozen=True)
class Stage:
    """One stage of an incremental run: evolve with `layout` until the fraction `until` of the budget is spent
    (a fraction, so a budget override scales every stage)."""

    layout: str
    until: Fraction  # fraction of the evaluation budget (after the initial population) at which it ends


@dataclass(frozen=True)
class Adaptive:
    """End a stage early when the QD score gained less than `min_improvement` (relative) over the last
    `window` generations of that stage."""

    window: int
    min_improvement: float


@dataclass(frozen=True)
class EvolveConfig:
    """One `dyret evolve` run as data: the stages (layout upgrades), budget, emitter and grid; written
    into the run directory as config.yaml so a run can be resumed and its library traced back
    (docs/evolve.md)."""

    name: str
    stages: tuple[Stage, ...]
    evals: int = 30_000
    init: int = 1_000
    batch: int = 100
    sigma: float = 0.2
    probability: float = 1.0
    dims: tuple[int, int] = (20, 20)
    turn_range: tuple[float, float] = (-1.0, 1.0)
    speed_range: tuple[float, float] = (-0.3, 0.3)
    seed: int = 0
    adaptive: Adaptive | None = None
    snapshots: tuple[int, ...] | None = None  # None: generation 0, each upgrade and the last
    checkpoint_every: int = 5
    eval: EvalConfig = field(default_factory=EvalConfig)
    layouts: dict[str, dict] = field(default_factory=dict)  # custom layouts, as written in the config
    description: str = ""
    source: str = ""  # where it was loaded from (not part of the resolved config)

    # -- derived -------------------------------------------------------------------------------------
    def layout(self, name: str) -> Layout:
        """The genome layout by name: one the config itself defines under `layouts:` wins over a built-in one."""
        if name in self.layouts:
            spec = self.layouts[name]
            return layout_from_spec(name, spec.get("genes", []), fixed=spec.get("fixed"), where=f"layouts.{name}")
        return builtin_layout(name)

    @property
    def final_layout(self) -> str:
        """The last stage's layout, which a run's result and an exported library record as `final_layout`."""
        return self.stages[-1].layout

    def stage_ends(self) -> list[int]:
        """Evaluation count (after the initial population) at which each stage ends."""
        return [int(round(s.until * self.evals)) for s in self.stages]

    @property
    def cells(self) -> int:
        """The number of archive cells (turn-rate bins x speed bins), the denominator of coverage."""
        return self.dims[0] * self.dims[1]

    def to_dict(self) -> dict[str, Any]:
        """The config in the shape its YAML file has: a run directory stores it and `--resume` compares
        against it, so loading it back gives an equal config."""
        doc: dict[str, Any] = {
            "name": self.name, "description": self.description, "seed": self.seed, "evals": self.evals,
            "init": self.init, "batch": self.batch,
            "mutation": {"sigma": self.sigma, "probability": self.probability},
            "grid": {"dims": list(self.dims), "ranges": {"turn_rate": list(self.turn_range),
                                                         "speed": list(self.speed_range)}},
            "stages": [{"layout": s.layout, "until": _fraction_text(s.until)} for s in self.stages],
            "checkpoint_every": self.checkpoint_every, "eval": self.eval.to_dict(),
        }
        if self.adaptive:
            doc["adaptive"] = {"window": self.adaptive.window, "min_improvement": self.adaptive.min_improvement}
        if self.snapshots is not None:
            doc["snapshots"] = list(self.snapshots)
        if self.layouts:
            doc["layouts"] = self.layouts
        return doc


def _fraction_text(f: Fraction) -> str | int:
    return int(f) if f.denominator == 1 else f"{f.numerator}/{f.denominator}"


# -- validation helpers ------------------------------------------------------------------------------
# What a run can hold (docs/evolve.md, "Input limits"): beyond these a value does not make a bigger run, it
# makes pyribs allocate terabytes or a loop that never ends. Generous: 100x anything the paper uses.
MAX_EVALS = 100_000_000
MAX_INIT = 1_000_000
MAX_BATCH = 100_000
MAX_DIM = 1_000  # bins per descriptor
MAX_CELLS = 250_000  # bins_turn_rate * bins_speed (the archive holds solution arrays per cell)
MAX_SEED = 2**63 - 1
MAX_DESCRIPTOR = 100.0  # |grid range| in rad/s or m/s
MAX_SIGMA = 10.0  # genes live in [0, 1]
NAME_RE = re.compile(r"\A[A-Za-z0-9][A-Za-z0-9._-]{0,63}\Z")  # it names run directories: no / or newline


# Magnitudes a custom layout's genes and fixed values may take: what a rollout computes without
# overflowing or dividing into NaN (the runtime's tighter bounds are the library's: export leaves a gait
# outside them out, docs/library-format.md "Bounds").
PARAM_LIMITS = {"amplitude": (-6.3, 6.3), "offset": (-6.3, 6.3), "phase": (-10.0, 10.0), "duty": (0.0, 1.0),
                "period": (0.01, 100.0)}


def _until(v: Any, where: Where) -> Fraction:
    """A stage's end as a fraction of the budget: 0.5, or "1/3" exactly."""
    try:
        if isinstance(v, bool):
            raise ValueError
        if isinstance(v, str):
            f = Fraction(v.strip())
        elif finite_float(v) is not None:
            f = Fraction(v).limit_denominator(10_000)
        else:
            raise ValueError
    except (ValueError, ZeroDivisionError):
        where.fail(f"expected a fraction of the budget such as 0.5 or \"1/3\", got {shown(v)}")
    if not 0 < f <= 1:
        where.fail(f"expected a fraction of the budget in (0, 1], got {shown(v)}")
    return f


def _range(v: Any, where: Where) -> tuple[float, float]:
    lo, hi = ListOf(Number(-MAX_DESCRIPTOR, MAX_DESCRIPTOR), 2, 2)(v, where)
    if not lo < hi:
        where.fail(f"low must be below high, got [{lo}, {hi}]")
    return lo, hi


def _any(v: Any, where: Where) -> Any:  # a section checked by its own code (eval:, layouts:)
    return v


_RANGE = Custom(_range, "[low, high]")
_COUNT = Number(1, 1_000_000, integer=True)
_LAYOUT = Record({"genes": Field(ListOf(Custom(_any, "a gene {param, joints, range}"), min_len=1),
                                 help="a non-empty list of {param, joints, range}"),
                  "fixed": Field(Record({p: Field(Number(*lim), OMIT) for p, lim in PARAM_LIMITS.items()}), {})})
# An evolve config file, key by key (docs/evolve.md lists them); the checks between keys follow in
# config_from_dict.
CONFIG = Record({
    "name": Field(Text(NAME_RE, "letters, digits, '.', '_', '-' (1-64, not starting with '.', '_' or '-')"),
                  "custom"),
    "description": Field(Text(), ""),
    "seed": Field(Number(0, MAX_SEED, integer=True), 0),
    "evals": Field(Number(0, MAX_EVALS, integer=True), 30_000),
    "init": Field(Number(1, MAX_INIT, integer=True), 1_000),
    "batch": Field(Number(1, MAX_BATCH, integer=True), 100),
    "mutation": Field(Record({"sigma": Field(Number(0.0, MAX_SIGMA, open_lo=True), 0.2),
                              "probability": Field(Number(0.0, 1.0, open_lo=True), 1.0)}), {}),
    "grid": Field(Record({"dims": Field(ListOf(Number(1, MAX_DIM, integer=True), 2, 2), (20, 20)),
                          "ranges": Field(Record({"turn_rate": Field(_RANGE, (-1.0, 1.0)),
                                                  "speed": Field(_RANGE, (-0.3, 0.3))}), None)}), {}),
    "stages": Field(ListOf(Record({"layout": Field(Text()), "until": Field(Custom(_until, "a fraction"), None)}),
                           min_len=1), help="a non-empty list of {layout, until}"),
    "adaptive": Field(Maybe(Record({"window": Field(_COUNT, 20),
                                    "min_improvement": Field(Number(0.0, 1e6), 0.01)})), None),
    "snapshots": Field(Maybe(ListOf(Number(0, MAX_EVALS, integer=True), max_len=MAX_EVALS)), None),
    "checkpoint_every": Field(_COUNT, 5),
    "eval": Field(Custom(_any, "a mapping of EvalConfig fields"), None),
    "layouts": Field(Maybe(MapOf(_LAYOUT)), None),
})


def _check_gene_ranges(genes: tuple, where: Where) -> None:
    for i, gene in enumerate(genes):
        if isinstance(gene, dict) and gene.get("param") in PARAM_LIMITS and isinstance(gene.get("range"), list):
            for k, v in enumerate(gene["range"][:2]):
                Number(*PARAM_LIMITS[gene["param"]])(v, where.item(i).key("range").item(k))


def config_from_dict(doc: Any, where: str, name: str | None = None) -> EvolveConfig:
    """An evolve config from a parsed file (or a run's config.yaml), checked whole: each key by CONFIG, then
    the layouts, the stage schedule and that the layouts nest."""
    root = Where(where)
    if not isinstance(doc, dict):
        root.fail("expected a mapping at the top level")
    c = CONFIG({"name": name or "custom", **doc}, root)

    layouts: dict[str, dict] = {}
    for lname, raw in (doc.get("layouts") or {}).items():  # in the order written: config.yaml records them so
        spec, w = c["layouts"][str(lname)], root.key("layouts").key(lname)
        if lname in BUILTIN_LAYOUTS:
            w.fail(f"'{lname}' is a built-in layout; give a custom layout another name")
        _check_gene_ranges(spec["genes"], w.key("genes"))
        layout_from_spec(lname, list(spec["genes"]), fixed=spec["fixed"] or None, where=str(w))
        layouts[lname] = raw

    stages: list[Stage] = []
    raw_stages = c["stages"]
    for i, st in enumerate(raw_stages):
        w = root.key("stages").item(i)
        lay = st["layout"]
        if lay not in BUILTIN_LAYOUTS and lay not in layouts:
            w.key("layout").fail(f"unknown layout '{shown(lay)}' (known: {', '.join([*BUILTIN_LAYOUTS, *layouts])})")
        last = i == len(raw_stages) - 1
        if st["until"] is None and not last:
            w.fail("'until' is required for every stage but the last")
        until = Fraction(1) if st["until"] is None else st["until"]
        if stages and until <= stages[-1].until:
            w.fail(f"stages out of order: 'until' {_fraction_text(until)} is not after the previous stage's "
                   f"{_fraction_text(stages[-1].until)}")
        if last and until != 1:
            w.fail("the last stage must run to the end of the budget (until 1)")
        stages.append(Stage(lay, until))

    grid = c["grid"]
    dims = grid["dims"]
    if dims[0] * dims[1] > MAX_CELLS:
        root.key("grid").key("dims").fail(f"{dims[0]} x {dims[1]} is more than {MAX_CELLS} cells")
    ranges = grid["ranges"] or {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}
    adaptive = Adaptive(c["adaptive"]["window"], c["adaptive"]["min_improvement"]) if c["adaptive"] else None
    snapshots = tuple(sorted(set(c["snapshots"]))) if c["snapshots"] is not None else None
    seed = c["seed"]

    cfg = EvolveConfig(
        name=c["name"], description=c["description"], stages=tuple(stages), evals=c["evals"], init=c["init"],
        batch=c["batch"], sigma=c["mutation"]["sigma"], probability=c["mutation"]["probability"],
        dims=(dims[0], dims[1]), turn_range=tuple(ranges["turn_rate"]), speed_range=tuple(ranges["speed"]),
        seed=seed, adaptive=adaptive, snapshots=snapshots, checkpoint_every=c["checkpoint_every"],
        eval=_eval_config(c["eval"], root.key("eval"), seed), layouts=layouts,
    )
    from dyretkit.evolve.plan import StagePlan  # the layouts must nest: check it now, not at the upgrade

    StagePlan.from_config(cfg, where=where)
    return cfg


def _eval_config(doc: Any, where: Where, seed: int) -> EvalConfig:
    """The run's evaluation settings; its scenarios are drawn with the run's seed unless the config says."""
    if doc is None:
        doc = {}
    if isinstance(doc, dict) and "scenario_seed" not in doc:
        doc = {**doc, "scenario_seed": seed}
    return EvalConfig.from_dict(doc, where=where)


def resolve_config_path(name_or_path: str | Path) -> Path:
    """A config name or path -> its file: a `.yaml`/`.yml` name or an existing path is taken as a file,
    anything else must be one of the shipped names in sim/; an unknown one is a UserError listing them."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise UserError(f"{p}: config file not found")
        return p
    if str(name_or_path) in CONFIG_NAMES:
        return SIM_DIR / f"{name_or_path}.yaml"
    raise UserError(f"unknown config '{name_or_path}'{did_you_mean(str(name_or_path), CONFIG_NAMES)} "
                    f"(known: {', '.join(CONFIG_NAMES)}, or a path to a .yaml file)")


def load_config(name_or_path: str | Path = "quick", evals: int | None = None, init: int | None = None,
                seed: int | None = None) -> EvolveConfig:
    """A config by name (the paper's six and `quick`, from sim/) or path, with command-line overrides.
    `evals` is the budget after the initial population; stage boundaries are fractions, so they scale."""
    path = resolve_config_path(name_or_path)
    doc = read_yaml(path, "config")
    overrides = {"evals": evals, "init": init, "seed": seed}
    if isinstance(doc, dict):
        doc = {**doc, **{k: v for k, v in overrides.items() if v is not None}}
    cfg = config_from_dict(doc, str(path), name=path.stem)
    return _with_source(cfg, str(path))


def _with_source(cfg: EvolveConfig, source: str) -> EvolveConfig:
    from dataclasses import replace

    return replace(cfg, source=source)
