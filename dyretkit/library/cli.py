"""`dyret export` and `dyret library inspect|validate|diff` (docs/library-format.md)."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

from dyretkit.cliargs import count, fraction, grid_dims, tolerance
from dyretkit.errors import UserError
from dyretkit.fsutil import PNG_MAGIC, check_output
from dyretkit.library.location import library_argument, refuse_inside
from dyretkit.resources import portable_command


def _warned(func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Run a handler, then print any library warnings as one `dyret: warning:` line each."""

    def run(args: argparse.Namespace) -> int:
        from dyretkit.library.loader import LibraryWarning  # the loader imports MuJoCo: not for --help

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", LibraryWarning)
            try:
                return func(args)
            finally:
                for w in caught:
                    if issubclass(w.category, LibraryWarning):
                        sys.stderr.write(f"dyret: warning: {w.message}\n")
                    else:
                        warnings.showwarning(w.message, w.category, w.filename, w.lineno)

    return run


def _export_command(args: argparse.Namespace) -> str:
    cmd = ["dyret", "export", str(args.run_dir), "--name", args.name, "--version", args.version,
           "--out", str(args.out)]
    if args.min_normalized_fitness:
        cmd += ["--min-normalized-fitness", repr(args.min_normalized_fitness)]
    if args.max_spread is not None:
        cmd += ["--max-spread", repr(args.max_spread)]
    if args.within_servo_speed:
        cmd.append("--within-servo-speed")
    if args.certify is not None:
        cmd += ["--certify", args.certify]
    if args.certify_rule != "cell":
        cmd += ["--certify-rule", args.certify_rule]
    if args.fallback:
        cmd += ["--fallback", str(args.fallback)]
    if args.grid is not None:
        cmd += ["--grid", f"{args.grid[0]}x{args.grid[1]}"]
    if args.conditions is not None:
        cmd += ["--conditions", args.conditions]
    if args.allow_incomplete:
        cmd.append("--allow-incomplete")
    return portable_command(cmd)


def _cmd_export(args: argparse.Namespace) -> int:
    from dyretkit.library.export import export_run

    path, lib = export_run(args.run_dir, args.name, args.version, args.out, args.min_normalized_fitness,
                           args.allow_incomplete, command_line=_export_command(args), max_spread=args.max_spread,
                           within_servo_speed=args.within_servo_speed, certify_suite=args.certify,
                           workers=args.workers, fallback=args.fallback, grid=args.grid,
                           conditions_suite=args.conditions, certify_rule=args.certify_rule)
    from dyretkit.library.report import selection_summary

    print(f"exported {lib.manifest['selection']['exported']} primitives to {path} "
          f"({selection_summary(lib.manifest['selection'])})")
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    from dyretkit.library.loader import load_library
    from dyretkit.library.report import summary, write_heatmap

    lib = load_library(library_argument(args.path), allow_model_mismatch=args.allow_model_mismatch)
    png = None if args.no_png else Path(args.png) if args.png else Path(f"{lib.name}-{lib.version}.png")
    if png is not None:  # refused before anything is printed: a directory, a loop, a file that is no figure
        check_output(png, "PNG figure", PNG_MAGIC)
    print(summary(lib))
    if png is not None:
        write_heatmap(lib, png)
        print(f"heatmap     {png}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from dyretkit.library.loader import load_library

    lib = load_library(library_argument(args.path), allow_model_mismatch=args.allow_model_mismatch)
    print(f"OK {lib.path}: {lib.name} {lib.version}, {len(lib.primitives)} primitives, "
          f"content sha256 {lib.sha256}")
    if args.resimulate:
        from dyretkit.library.report import resimulate

        r = resimulate(lib, args.resimulate, workers=args.workers)
        devs = ", ".join(f"{k} {v:.3g} ({r.worst[k]})" for k, v in r.max_dev.items())
        print(f"re-simulated {len(r.ids)} of {len(lib.primitives)}: max |recorded - simulated| {devs}")
        if r.fell:
            raise UserError(f"{lib.path}: re-simulated primitive(s) fell: {' '.join(r.fell)}")
        if not r.ok(args.tolerance):
            raise UserError(f"{lib.path}: re-simulated descriptors differ from the recorded ones by more than "
                            f"{args.tolerance:g} (the model or the evaluator changed: re-export)")
    return 0


def _cmd_robustness(args: argparse.Namespace) -> int:
    import json

    from dyretkit.library.loader import load_library
    from dyretkit.library.robustness import load_suite, run_suite, write_png

    suite = load_suite(args.suite)  # a bad suite is refused before the library is read or anything runs
    lib = load_library(library_argument(args.library), allow_model_mismatch=args.allow_model_mismatch)
    if args.png:
        check_output(args.png, "PNG figure", PNG_MAGIC)
        refuse_inside(lib, args.png)
    report = run_suite(lib, suite, workers=args.workers or None, limit=args.limit or None)
    from dyretkit.library.conditions import condition_shifts, table_lines

    shifts = condition_shifts(lib)  # the library's own table beside what the suite measured
    if shifts is not None:
        report.table, report.table_json = table_lines(lib), [c.to_dict() for c in shifts]
    print(json.dumps(report.to_dict(), indent=2) if args.json else report.text())
    if args.png:
        write_png(report, args.png, lib)
        if not args.json:
            print(f"figure      {args.png}")
    return 0


def _cmd_diff(args: argparse.Namespace) -> int:
    from dyretkit.library.loader import LibraryWarning, load_library
    from dyretkit.library.report import diff

    # A diff compares content; the model in use does not matter (the output says if the two differ).
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LibraryWarning)
        a = load_library(library_argument(args.a), allow_model_mismatch=True)
        b = load_library(library_argument(args.b), allow_model_mismatch=True)
    print(diff(a, b).text(a, b))
    return 0


_PATH_HELP = ("a library's name under primitives/ (e.g. dyret-default), a version directory, a library "
              "directory (the version its default-version file names, else its newest) or a primitives/ root "
              "holding one library")


def register(sub: argparse._SubParsersAction) -> None:
    """Add `dyret export` and `dyret library` with its sub-commands (inspect, validate, robustness, diff)."""
    p = sub.add_parser("export", help="export a `dyret evolve` run directory as a versioned primitive library",
                       description="Write OUT/NAME/VERSION/ (manifest.json, manifest.sha256, primitives.csv) from "
                                   "a run directory: gaits that did not fall, optionally above a normalised "
                                   "fitness. An existing version is never overwritten.")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run directory `dyret evolve` wrote")
    p.add_argument("--name", required=True, help="library name, e.g. dyret-default")
    p.add_argument("--version", required=True, help="semantic version X.Y.Z")
    p.add_argument("--out", type=Path, default=Path("primitives"), help="libraries root (default: primitives)")
    p.add_argument("--min-normalized-fitness", type=fraction, default=0.0, metavar="F",
                   help="export only gaits with normalised fitness >= F (default 0)")
    p.add_argument("--max-spread", type=float, default=None, metavar="CELLS",
                   help="robust runs: export only gaits that fell in none of their scenarios and whose speed and "
                        "turn-rate std across them are within CELLS grid cells (docs/robustness.md)")
    p.add_argument("--within-servo-speed", action="store_true",
                   help="leave out gaits whose joints outrun a servo's no-load speed on the nominal model (one "
                        "nominal rollout per gait)")
    p.add_argument("--certify", default=None, metavar="SUITE",
                   help="export only gaits that stay upright and within one grid cell of their labels in every "
                        "run of a robustness suite (a name under sim/suites/, e.g. held-out, or a file; "
                        "docs/robustness.md, 'Certification')")
    p.add_argument("--certify-rule", choices=("cell", "upright"), default="cell",
                   help="what --certify asks of a gait in every run: 'cell' (default) upright and within one grid "
                        "cell of its label; 'upright' only that it never falls (for a library whose condition "
                        "table says where each gait goes: docs/decisions/0020-dense-library-per-condition-labels.md)")
    p.add_argument("--conditions", default=None, metavar="SUITE",
                   help="label every exported gait under every condition of a suite (a name under sim/suites/, "
                        "e.g. conditions, or a file), simulated in one batch, into conditions.csv (schema 1.2; "
                        "docs/robustness.md, 'Labels per condition')")
    p.add_argument("--fallback", type=count, default=0, metavar="K",
                   help="a cell whose final elite is left out gets its K newest distinct earlier elites from "
                        "the run's snapshots in turn, each through the same filters (default 0; "
                        "docs/robustness.md, 'Labels that hold')")
    p.add_argument("--grid", type=grid_dims, default=None, metavar="TxS",
                   help="the library's grid, T turn-rate by S speed bins, when it differs from the run's: the "
                        "precision its labels promise (--certify checks one cell of it) and one gait per "
                        "cell, of those that pass the one labelled nearest its centre (docs/robustness.md, 'A grid the labels keep')")
    p.add_argument("--workers", type=count, default=0,
                   help="worker processes for --certify and --conditions (default: all cores)")
    p.add_argument("--allow-incomplete", action="store_true", help="export a run that has not finished")
    p.set_defaults(func=_warned(_cmd_export))

    lib = sub.add_parser("library", help="inspect, validate or diff primitive libraries")
    lsub = lib.add_subparsers(dest="library_command", metavar="ACTION", parser_class=type(lib))
    lib.set_defaults(func=lambda args: (lib.print_help(), 2)[1])

    p = lsub.add_parser("inspect", help="summary and a heatmap PNG of a library")
    p.add_argument("path", metavar="PATH", help=_PATH_HELP)
    p.add_argument("--png", help="heatmap file (default: ./NAME-VERSION.png; never inside the library)")
    p.add_argument("--no-png", action="store_true", help="print the summary only")
    p.add_argument("--allow-model-mismatch", action="store_true",
                   help="load a library exported for another model (with a warning)")
    p.set_defaults(func=_warned(_cmd_inspect))

    p = lsub.add_parser("validate", help="check schema, checksums, model and every primitive; exit 2 if bad")
    p.add_argument("path", metavar="PATH", help=_PATH_HELP)
    p.add_argument("--allow-model-mismatch", action="store_true",
                   help="load a library exported for another model (with a warning)")
    p.add_argument("--resimulate", type=count, default=0, metavar="N",
                   help="also re-simulate a deterministic sample of N primitives and compare descriptors")
    p.add_argument("--tolerance", type=tolerance, default=1e-9, help="for --resimulate (default 1e-9)")
    p.add_argument("--workers", type=count, default=1, help="for --resimulate (default 1)")
    p.set_defaults(func=_warned(_cmd_validate))

    p = lsub.add_parser("robustness", help="re-simulate a library under a suite of conditions: share of gaits "
                                           "within one grid cell of their labels, falls, label errors",
                        description="Simulate every primitive (or --limit N of them) again under each condition "
                                    "of a suite (sim/suites/NAME.yaml or a YAML file) and report, per condition, "
                                    "the share of runs within one grid cell of their labels, the share that fell, "
                                    "and p50/p90 of |delta speed| and |delta turn rate| (docs/robustness.md).")
    p.add_argument("library", metavar="LIB", help="a library path, or a library name under primitives/ "
                                                 "(e.g. dyret-default: its default-version, else its newest)")
    p.add_argument("--suite", default="default", metavar="NAME|FILE",
                   help="a suite of sim/suites/ by name, or a suite YAML file (default: default)")
    p.add_argument("--limit", type=count, default=0, metavar="N",
                   help="only a deterministic sample of N primitives (default: all)")
    p.add_argument("--workers", type=count, default=0, help="worker processes (default: all cores)")
    p.add_argument("--json", action="store_true", help="the report as JSON on stdout")
    p.add_argument("--png", metavar="FILE", help="bars per condition (never inside the library)")
    p.add_argument("--allow-model-mismatch", action="store_true",
                   help="re-simulate a library made for another model version")
    p.set_defaults(func=_warned(_cmd_robustness))

    p = lsub.add_parser("diff", help="added, removed and changed primitives; coverage change")
    p.add_argument("a", metavar="A", help="the old library (" + _PATH_HELP + ")")
    p.add_argument("b", metavar="B", help="the new library, same forms as A")
    p.set_defaults(func=_warned(_cmd_diff))
