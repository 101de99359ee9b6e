"""The shape of the package (issue 14): what `dyret --help` costs, and that imports run one way."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("mujoco", "ribs", "rerun")

_HELP_PROBE = """
import contextlib, io, json, sys
from dyretkit.cli import build_parser, main
parser = build_parser()
commands = sorted(parser._subparsers._group_actions[0].choices)
for argv in [["--help"]] + [[c, "--help"] for c in commands]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        main(argv)
print(json.dumps({"commands": commands,
                  "heavy": sorted({m.split(".")[0] for m in sys.modules} & set(sys.argv[1:]))}))
"""


def test_help_imports_no_mujoco_ribs_or_rerun():
    """`dyret --help` and every `dyret COMMAND --help` are answered without importing the physics engine,
    the evolver or the viewer: each costs seconds of start-up on these machines."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", _HELP_PROBE, *HEAVY], capture_output=True, text=True,
                         timeout=120, env=env, cwd=REPO, check=True)
    probe = json.loads(out.stdout.strip().splitlines()[-1])
    assert {"run", "evolve", "library", "bench", "can"} <= set(probe["commands"])
    assert probe["heavy"] == []


_RUN_PROBE = """
import json, sys
from dyretkit.cli import main
rc = main(sys.argv[1:])
print(json.dumps({"rc": rc, "rerun": "rerun" in sys.modules, "scipy": "scipy" in sys.modules}))
"""


def test_a_run_logged_to_mcap_alone_does_not_import_rerun_or_scipy(tmp_path):
    """`dyret serve` and `dyret run --log-dir` log MCAP; the Rerun SDK (about a second of start-up, paid by
    every `dyret serve` a test starts) is imported only for a recording that draws (--rrd, a viewer), and
    scipy (adaptation's Cholesky solves, ~0.4 s) only for a run that adapts."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", _RUN_PROBE, "run", "--speed", "0.05", "--duration", "0.3", "--quiet",
                          "--log-dir", str(tmp_path / "log")], capture_output=True, text=True, timeout=120, env=env,
                         cwd=REPO)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"rc": 0, "rerun": False, "scipy": False}, \
        out.stderr[-2000:]
    assert any((tmp_path / "log").rglob("run.mcap"))


_EVOLVE_LOG_PROBE = """
import json, sys
from pathlib import Path
import numpy as np
from dyretkit.record.evolve_log import EvolveLogger
with EvolveLogger(Path(sys.argv[1]), metadata={}) as log:
    log.generation(0, 10, "simple", {"coverage": 0.1}, np.zeros((4, 4)), (-1.0, 1.0, -0.3, 0.3))
print(json.dumps({"rerun": "rerun" in sys.modules}))
"""


def test_an_evolve_log_without_an_rrd_does_not_import_rerun(tmp_path):
    """The same for `dyret evolve` (and each run of `dyret experiment`): its log is MCAP unless --rrd."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-c", _EVOLVE_LOG_PROBE, str(tmp_path)], capture_output=True, text=True,
                         timeout=120, env=env, cwd=REPO)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"rerun": False}, out.stderr[-2000:]
    assert (tmp_path / "evolve.mcap").is_file()


# --- imports run one way (docs/architecture.md, "Stages and the direction of imports") -----------------

# Each stage and the stages it may import directly; what those may import, it may import too. Anything in
# FOUNDATION may be imported by every stage. Commands (`cli`/`bench` modules and `dyret serve`) sit on top
# and may import any stage; no stage imports a command.
FOUNDATION = {"dyretkit", "errors", "userdata", "schema", "fsutil", "clock", "resources", "lazy", "procutil",
              "heatmap"}
STAGES: dict[str, set[str]] = {
    "robot": set(),
    "gait": {"robot"},
    "evaluate": {"gait"},
    "can": {"robot"},
    "bus": {"can"},
    "record": {"gait"},
    "evolve": {"evaluate", "record"},
    "experiment": {"evolve"},
    "library": {"evaluate"},
    "export": {"library", "evolve"},  # dyretkit.library.export: reads a run directory, writes a library
    "estimate": {"bus"},  # the state estimator: bus feedback in, an Estimate out (robot side)
    "runtime": {"library", "bus", "record", "estimate"},
    "remote": {"runtime"},
    "lab": {"runtime", "evaluate"},  # the harness that runs the runtime in simulation; never on the robot
}
STAGE_OF_MODULE = {"dyretkit.library.export": "export", "dyretkit.library.earlier": "export",  # earlier: a run's snapshots
                   "dyretkit.library.grid": "export"}  # grid: a run's elites on the library's grid
COMMAND_MODULES = {"dyretkit.cli", "dyretkit.cliargs", "dyretkit.bench", "dyretkit.remote.serve"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _runtime_nodes(tree):
    """ast.walk without `if TYPE_CHECKING:` blocks (imports a type checker reads but Python never runs)."""
    import ast

    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            todo.extend(node.orelse)
            continue
        todo.extend(ast.iter_child_nodes(node))


def import_graph() -> dict[str, set[str]]:
    """Every import of a dyretkit module by a dyretkit module, at module level or inside a function
    (`from dyretkit.x import y` counts as importing `dyretkit.x.y` when y is a module)."""
    import ast

    modules = {_module_name(p): p for p in (REPO / "dyretkit").rglob("*.py") if "_shipped" not in p.parts}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        for node in _runtime_nodes(ast.parse(path.read_text(), str(path))):
            ours = (node.module or "").startswith("dyretkit") if isinstance(node, ast.ImportFrom) else False
            if isinstance(node, ast.ImportFrom) and node.level == 0 and ours:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[mod] |= {t for t in targets if t in modules and t != mod}
    return graph


def stage_of(module: str) -> str:
    if module in STAGE_OF_MODULE:
        return STAGE_OF_MODULE[module]
    parts = module.split(".")
    if module in COMMAND_MODULES or parts[-1] in ("cli", "bench"):
        return "commands"
    name = parts[1] if len(parts) > 1 else "dyretkit"
    return "foundation" if name in FOUNDATION else name


def _reachable(stage: str) -> set[str]:
    seen, todo = set(), [stage]
    while todo:
        for s in STAGES[todo.pop()]:
            if s not in seen:
                seen.add(s)
                todo.append(s)
    return seen


def test_declared_stage_order_is_acyclic_and_complete():
    for stage in STAGES:
        assert stage not in _reachable(stage), f"stage {stage} reaches itself"
    stages = {stage_of(m) for m in import_graph()}
    assert stages - {"foundation", "commands"} == set(STAGES), "a package without a declared stage"


def test_no_import_from_a_later_stage():
    bad = []
    for src, targets in import_graph().items():
        s = stage_of(src)
        for dst in targets:
            d = stage_of(dst)
            if s == "commands" or d == "foundation" and s != "foundation" or d == s:
                continue
            if d == "commands" or s == "foundation" or d not in _reachable(s):
                bad.append(f"{src} ({s}) imports {dst} ({d})")
    assert bad == []


def test_no_import_cycle():
    """Tarjan over modules: a cycle hidden in function bodies is still a cycle."""
    graph = import_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert cycles == []


def test_the_can_backend_reaches_neither_the_emulator_nor_mujoco():
    """The emulator is handed to `CanBus` as a peer (`bus.registry.can_bus` builds it for --emulate), so
    the host's backend and its parts import neither it nor the simulator, even inside functions."""
    graph = import_graph()
    seen, todo = set(), ["dyretkit.bus.can"]
    while todo:
        for m in graph[todo.pop()]:
            if m not in seen:
                seen.add(m)
                todo.append(m)
    assert {"dyretkit.bus.can_transport", "dyretkit.bus.failsafe", "dyretkit.can.protocol"} <= seen
    assert not seen & {"dyretkit.can.emulator", "dyretkit.robot.physics", "dyretkit.robot.build"}


# Robot side and lab side (docs/architecture.md): what ships to the robot never reaches the harness that
# measures it in simulation, the evolver or the paper's experiment, directly or through another module.
ROBOT_SIDE = ("runtime", "bus", "remote", "estimate")
LAB_SIDE = ("lab", "evolve", "experiment")


def test_the_robot_side_never_imports_the_lab_side():
    graph = import_graph()
    robot = [m for m in graph if stage_of(m) in ROBOT_SIDE]
    assert "dyretkit.runtime.runtime" in robot and "dyretkit.bus.can" in robot
    bad = []
    for start in robot:
        seen, todo = set(), [start]
        while todo:
            for m in graph[todo.pop()]:
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        bad += [f"{start} reaches {m}" for m in sorted(seen) if stage_of(m) in LAB_SIDE]
    assert bad == []


def test_the_lab_side_is_where_the_harness_lives():
    """The modules that measure the runtime in simulation sit under `dyretkit.lab`, not beside the tick."""
    modules = set(import_graph())
    assert {"dyretkit.lab.compare", "dyretkit.lab.scenario", "dyretkit.lab.sampled"} <= modules
    assert not {"dyretkit.runtime.compare", "dyretkit.runtime.scenario", "dyretkit.runtime.sampled",
                "dyretkit.runtime.bench"} & modules


# --- one fall rule ---------------------------------------------------------------------------------------

def test_one_fall_rule_in_evaluator_runtime_and_simulator():
    """The evaluator's traces, the runtime's body check and the simulated robot give the verdict of
    `dyretkit.robot.fall.fallen` on the same poses; EvalConfig's defaults are that module's thresholds."""
    import numpy as np
    from estimate_helpers import estimate_of

    from dyretkit.evaluate.config import EvalConfig
    from dyretkit.evaluate.traces import KNEES, NSENSOR, QUAT, fallen_mask
    from dyretkit.robot import fall
    from dyretkit.runtime.measure import Achieved

    cfg = EvalConfig()
    assert (cfg.tilt_limit_rad, cfg.min_height_m, cfg.knee_min_height_m) == (
        fall.TILT_LIMIT_RAD, fall.MIN_HEIGHT_M, fall.KNEE_MIN_HEIGHT_M)
    rng = np.random.default_rng(3)
    n = 400
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    height = rng.uniform(0.1, 0.4, n)
    knees = rng.uniform(0.0, 0.1, (n, 4))
    samples = np.zeros((n, 1, NSENSOR))
    samples[:, 0, QUAT], samples[:, 0, 2] = quat, height
    samples[:, 0, KNEES] = np.repeat(knees, 3, axis=1)  # x, y, z of each knee; z is what counts
    expected = fall.fallen(quat, height, knees)
    assert 0 < expected.sum() < n
    assert np.array_equal(fallen_mask(samples, cfg)[:, 0], expected)
    achieved = Achieved(1)  # the runtime's check, on the estimate (tilt, height, knees from kinematics)
    got = [achieved.fallen(estimate_of(q, h, k)) for q, h, k in zip(quat, height, knees, strict=True)]
    assert got == list(expected)


# --- the robot side senses, it is not told the truth (issue 25) ------------------------------------------

TRUTH_NAMES = {"BodyState", "body_state"}  # the simulator's truth: a type and SimRobot's method
TRUTH_ATTRIBUTES = {"body", "body_state", "knee_heights_true"}


def truth_reads(paths) -> list[str]:
    """Every mention of the simulator's body truth in `paths`: the BodyState type or an import of it, and
    any `.body` / `.body_state` attribute (Feedback.body, bus.body(), SimRobot.body_state())."""
    out = []
    for path in paths:
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            where = f"{path.relative_to(REPO)}:{getattr(node, 'lineno', 0)}"
            if isinstance(node, ast.Name) and node.id in TRUTH_NAMES:
                out.append(f"{where} names {node.id}")
            elif isinstance(node, ast.Attribute) and node.attr in TRUTH_ATTRIBUTES | TRUTH_NAMES:
                out.append(f"{where} reads .{node.attr}")
            elif isinstance(node, ast.ImportFrom):
                out += [f"{where} imports {a.name}" for a in node.names if a.name in TRUTH_NAMES]
            elif isinstance(node, ast.ClassDef):
                out += [f"{where} defines {node.name}.{f.name}() (a recorder of truth)" for f in node.body
                        if isinstance(f, ast.FunctionDef) and f.name in TRUTH_ATTRIBUTES]
    return out


def test_the_robot_side_reads_no_simulator_truth():
    """The runtime, the estimator and the remote side act on what DyRET senses (joints, IMU, mocap), never
    on `Feedback.body` / `bus.body()` / `BodyState`: only a simulator knows those."""
    paths = [p for pkg in ("runtime", "estimate", "remote") for p in sorted((REPO / "dyretkit" / pkg).rglob("*.py"))]
    assert len(paths) > 20
    assert truth_reads(paths) == []


def test_the_truth_check_sees_a_read_of_the_body(tmp_path):
    """The check above is not vacuous: each form of reading the truth is caught."""
    bad = REPO / "tests" / f"_truth_probe_{os.getpid()}.py"
    bad.write_text("from dyretkit.robot.state import BodyState\n"
                   "def f(fb, bus, robot) -> BodyState:\n    return fb.body, bus.body(), robot.body_state()\n"
                   "class Sink:\n    def body(self, t_ns, body): ...\n")
    try:
        found = truth_reads([bad])
    finally:
        bad.unlink()
    assert len(found) == 6, found


# --- what a newcomer meets first -------------------------------------------------------------------------

def _missing_help(parser, path: list[str]) -> list[str]:
    import argparse

    missing = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helped = {a.dest for a in action._choices_actions if a.help}
            for name, sub in action.choices.items():
                if name not in helped:
                    missing.append(" ".join([*path, name]))
                missing += _missing_help(sub, [*path, name])
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)) and not action.help:
            missing.append(" ".join([*path, "/".join(action.option_strings) or action.dest]))
    return missing


def test_every_subcommand_and_option_has_help():
    from dyretkit.can.cli import OLD_SPELLINGS
    from dyretkit.cli import build_parser

    hidden = {f"dyret {old}" for old in OLD_SPELLINGS}  # unlisted on purpose: `dyret --help` shows the new one
    assert [m for m in _missing_help(build_parser(), ["dyret"]) if m not in hidden] == []


def test_old_spellings_still_run_and_are_not_listed(capsys):
    """`dyret emulator` is `dyret can emulator` now; old scripts keep working, `dyret --help` lists only
    the new spelling."""
    import contextlib

    from dyretkit.can.cli import OLD_SPELLINGS
    from dyretkit.cli import main

    with contextlib.suppress(SystemExit):
        main(["--help"])
    listing = capsys.readouterr().out
    for old, new in OLD_SPELLINGS.items():
        assert f"    {old} " not in listing
        helps = []
        for argv in (old.split(), new.split()):
            with contextlib.suppress(SystemExit):
                main([*argv, "--help"])
            helps.append(capsys.readouterr().out.split("\n", 1)[1])  # after "usage: dyret ..."
        assert helps[0].split("options:")[1] == helps[1].split("options:")[1]  # the same options


def test_library_commands_take_a_library_name_from_any_directory(tmp_path, monkeypatch, capsys):
    from dyretkit.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["library", "validate", "dyret-default"]) == 0
    assert "OK " in capsys.readouterr().out
    assert main(["library", "diff", "dyret-default", "dyret-default"]) == 0
    assert "changed (0)" in capsys.readouterr().out
    assert main(["library", "validate", "no-such-library"]) == 2
    assert "no-such-library: no such library directory" in capsys.readouterr().err


def test_heatmap_has_a_legend_and_spans_every_gait(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from dyretkit.heatmap import draw_fitness_grid

    grid = np.full((4, 3), np.nan)
    grid[1, 1] = 0.7
    fallen = np.zeros((4, 3), dtype=bool)
    fallen[2, 0] = True
    points = np.array([[-1.28, 0.0], [1.45, 0.1], [0.0, 0.0]])
    fig, ax = plt.subplots()
    try:
        draw_fitness_grid(ax, grid, (-1.0, 1.0), (-0.3, 0.3), fallen=fallen, points=points)
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        lo, hi = ax.get_xlim()
    finally:
        plt.close(fig)
    assert "empty" in labels and "elite fell" in labels
    assert lo < -1.28 and hi > 1.45


def test_metrics_png_shows_the_qd_score(monkeypatch, tmp_path):
    import matplotlib.pyplot as plt

    from dyretkit.evolve import plots

    made = []
    real = plt.subplots

    def spy(*a, **kw):
        fig, axes = real(*a, **kw)
        made.append(axes)
        return fig, axes

    monkeypatch.setattr(plots.plt, "subplots", spy)
    rows = [{"generation": g, "precision": 0.5, "coverage": 0.1 * g, "reliability": 0.05 * g,
             "qd_score": 3.0 * g} for g in range(4)]
    plots.save_metric_curves(tmp_path / "metrics.png", rows, [], "t")
    (axes,) = made
    qd = [ax for ax in axes if "QD score" in ax.get_ylabel()]
    assert len(qd) == 1 and list(qd[0].lines[0].get_ydata()) == [0.0, 3.0, 6.0, 9.0]
    assert (tmp_path / "metrics.png").stat().st_size > 0


def test_one_null_recorder_and_the_recorder_protocol():
    """`NullRecorder` is defined once (record/null.py) and every name for it is that class; the real
    recorder and the null one both have every method of `RecorderLike`."""
    import dyretkit.record as record
    from dyretkit.record.null import NullRecorder, RecorderLike
    from dyretkit.record.recorder import NullRecorder as from_recorder
    from dyretkit.record.recorder import Recorder
    from dyretkit.runtime.recording import NullRecorder as from_runtime

    assert record.NullRecorder is from_recorder is from_runtime is NullRecorder
    assert isinstance(NullRecorder(), RecorderLike)
    methods = [m for m in dir(RecorderLike) if not m.startswith("_")]
    assert "joint_state" in methods and all(callable(getattr(Recorder, m, None)) for m in methods)


LAZY_WITHOUT_TYPE_CHECKING: set[str] = set()  # every lazy package shows its exports to a type checker


def _lazy_package(tree: ast.Module) -> tuple[dict[str, str], dict[str, str], list[str]]:
    """(lazy name -> module, name -> module a type checker sees imported, literal `__all__`) of a
    package's `__init__`: the mapping is the dict handed to `lazy_exports` (directly or as `_EXPORTS`)."""
    lazy: dict[str, str] = {}
    seen: dict[str, str] = {}
    dunder_all: list[str] = []
    assigned: dict[str, ast.expr] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            assigned[node.targets[0].id] = node.value
            if node.targets[0].id == "__all__" and isinstance(node.value, ast.List):
                dunder_all = list(ast.literal_eval(node.value))
        blocks = [node]
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            blocks = node.body
        for imp in blocks:
            if isinstance(imp, ast.ImportFrom) and imp.module and imp.module.startswith("dyretkit."):
                seen.update({a.asname or a.name: imp.module for a in imp.names})
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy_exports":
            arg = node.args[1]
            lazy = ast.literal_eval(assigned[arg.id] if isinstance(arg, ast.Name) else arg)
    return lazy, seen, dunder_all


def test_lazy_packages_show_every_export_to_a_type_checker():
    """A lazy export (`dyretkit.lazy`) is invisible to mypy unless the package also imports it where only
    a type checker looks: every name a package exports lazily is imported, at the top or under
    `if TYPE_CHECKING:`, from the module the lazy mapping names, and `__all__` lists exactly those names."""
    checked = []
    for init in sorted((REPO / "dyretkit").rglob("__init__.py")):
        pkg = _module_name(init)
        lazy, seen, dunder_all = _lazy_package(ast.parse(init.read_text()))
        if not lazy or pkg in LAZY_WITHOUT_TYPE_CHECKING:
            continue
        checked.append(pkg)
        assert {n: seen.get(n) for n in lazy} == lazy, pkg
        assert sorted(dunder_all) == sorted(lazy), pkg
    assert {"dyretkit.evaluate", "dyretkit.evolve", "dyretkit.experiment", "dyretkit.library",
            "dyretkit.record", "dyretkit.robot"} <= set(checked)


def test_run_report_table_prints_units():
    """The first table a newcomer sees (`dyret run`) names the unit of every column."""
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.library import load_library
    from dyretkit.runtime.config import RuntimeConfig
    from dyretkit.runtime.report import format_text
    from dyretkit.runtime.runtime import play
    from dyretkit.runtime.script import constant_script

    lib = load_library(REPO / "primitives" / "dyret-default")
    lines = format_text(play(lib, LoopbackBus(), constant_script(0.05, 0.0, 0.3), RuntimeConfig())).splitlines()
    header, units = lines[1].split(), lines[2].split()
    assert header[:3] == ["#", "label", "cmd"] and units[0] == "units"
    assert units[1:7] == ["m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s"]
