"""`dyret experiment`: the paper's comparison (or your own) as one resumable command."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dyretkit.cliargs import count, positive_int, seed
from dyretkit.errors import UserError
from dyretkit.experiment.design import Experiment
from dyretkit.experiment.runner import Runner, reap_orphans
from dyretkit.fsutil import exclusive_lock
from dyretkit.resources import portable_command

PAPER = "simple,medium,complex,incremental,incremental2,incremental3"




def register(sub: argparse._SubParsersAction) -> None:
    """Add `dyret experiment`."""
    p = sub.add_parser("experiment", help="run configurations x repetitions, resumable, then metrics, "
                       "statistics, figures and table (the paper's §4)",
                       description="Run every configuration x repetition (seeds from --seed), resumable after a "
                       "kill, then compute reference-map metrics, pairwise tests, the paper's figures 3-5 and a "
                       "results table. Re-running the same command resumes.")
    p.add_argument("--configs", default=PAPER, help=f"comma-separated config names or YAML paths (default {PAPER})")
    p.add_argument("--reps", type=positive_int, default=15, help="repetitions per configuration (default 15)")
    p.add_argument("--evals", type=count, help="evaluation budget after the initial population (default: config's)")
    p.add_argument("--init", type=positive_int, help="initial population size (default: config's)")
    p.add_argument("--seed", type=seed, default=1, help="base seed; each run's seed derives from it (default 1)")
    p.add_argument("--out", required=True, type=Path, help="experiment directory (created, or resumed)")
    p.add_argument("--jobs", type=positive_int, help="runs at a time (default: one per core; 1 with --dask)")
    p.add_argument("--workers", type=positive_int, help="evaluator processes per run (default: cores / jobs)")
    p.add_argument("--dask", metavar="ADDRESS", help="evaluate on a dask.distributed scheduler")
    p.add_argument("--snapshot-every", type=positive_int, default=1,
                   help="archive snapshot every N generations (default 1: every generation)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: recompute metrics, table and figures from the complete runs in --out "
                   "(also while the experiment runs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=handle)


def _budgets(exp: Experiment) -> dict[str, int]:
    """Load every config now (a typo fails before any run starts) and return each run's total evaluations."""
    from dyretkit.evolve import load_config

    out = {}
    for spec in exp.runs():
        cfg = load_config(spec.config, evals=exp.evals, init=exp.init, seed=spec.seed)
        out[spec.name] = int(cfg.init + cfg.evals)
    return out


def handle(args: argparse.Namespace) -> int:
    """`dyret experiment`: run or resume every configuration x repetition under an exclusive lock on the
    output directory, then write the report; exit 1 if any run failed (a re-run resumes it)."""
    from dyretkit.experiment.report import write_report

    out: Path = args.out
    if args.report_only:  # reads runs only, writes atomically: safe beside a running experiment (a peek)
        _, missing = write_report(out)
        _summary(out, missing)
        return 0
    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    if not configs:
        raise UserError("--configs: no configuration given")
    command = portable_command(["dyret", *sys.argv[1:]])
    exp = Experiment(configs=configs, reps=args.reps, seed=args.seed, evals=args.evals, init=args.init,
                     snapshot_every=args.snapshot_every)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory")
    budgets = _budgets(exp)  # before anything is created: a typo in --configs leaves no directory behind
    with exclusive_lock(out, "experiment directory"):  # flock: a killed experiment leaves no stale lock
        if (out / "experiment.json").exists():
            old = Experiment.load(out)
            diff = exp.mismatch(old)
            if diff:
                raise UserError(f"{out}: holds a different experiment ({'; '.join(diff)}); use another --out")
            exp.command_lines = [*old.command_lines, command]
        else:
            exp.command_lines = [command]
        exp.save(out, extra={"budgets": budgets})
        reaped = reap_orphans(out)
        if reaped:
            sys.stderr.write(f"dyret: killed {reaped} worker process(es) a killed experiment left behind\n")
        runner = Runner(exp, out, budgets, jobs=args.jobs, workers=args.workers, dask_address=args.dask,
                        progress=not args.no_progress)
        runner.run()
        if runner.failed:
            names = ", ".join(f"{n} (exit {c})" for n, c in runner.failed.items())
            sys.stderr.write(f"dyret: error: run(s) failed: {names}; see {out / 'logs'}; re-run to resume\n")
        _, missing = write_report(out)
    _summary(out, missing)
    return 1 if runner.failed else 0


def _summary(out: Path, missing: list[str]) -> None:
    print(f"results: {out / 'results.md'}, {out / 'results.csv'}; figures: {out / 'figures'}")
    if missing:
        print(f"partial: {len(missing)} run(s) not complete: {', '.join(missing)}")
