"""`dyret evolve`: run (or resume) MAP-Elites with incremental upgrades into a run directory."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dyretkit.cliargs import count, positive_int, seed
from dyretkit.errors import UserError
from dyretkit.resources import portable_command

DEFAULT_CONFIG = "quick"


def register(sub: argparse._SubParsersAction) -> None:
    """Add `dyret evolve`."""
    p = sub.add_parser("evolve", help="evolve a gait repertoire (MAP-Elites with incremental upgrades)",
                       description="Evolve a repertoire of gaits with MAP-Elites and incremental layout upgrades. "
                                   f"With no arguments: the '{DEFAULT_CONFIG}' config (about 6 minutes on 2 cores).")
    from dyretkit.evolve.config import CONFIG_NAMES  # the names the loader takes: help cannot drift from them

    names = ", ".join(f"{n} (default)" if n == DEFAULT_CONFIG else n for n in CONFIG_NAMES)
    p.add_argument("--config", default=None, metavar="NAME|FILE", help=f"{names}, or a YAML file")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run directory (default runs/evolve-<config>-<timestamp>)")
    p.add_argument("--evals", type=count, default=None, metavar="N",
                   help="evaluation budget after the initial population (stage boundaries scale with it)")
    p.add_argument("--init", type=positive_int, default=None, metavar="N", help="initial population size")
    p.add_argument("--seed", type=seed, default=None, metavar="S", help="random seed (default: the config's, 0)")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N", help="local worker processes (default all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="evaluate on this dask.distributed scheduler")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--snapshot-every", type=positive_int, default=None, metavar="G",
                   help="also snapshot the archive every G generations")
    p.add_argument("--rrd", default=None, metavar="FILE", help="also write a Rerun recording of the run")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=handle)


def handle(args: argparse.Namespace) -> int:
    """`dyret evolve`: start a run from a config, or `--resume` one with its stored settings (any other
    setting given with it is refused), then print a one-line summary and the run directory."""
    from dyretkit.evolve import load_config, run_evolution

    for name in ("evals", "init", "seed"):
        v = getattr(args, name)
        if v is not None and v < (1 if name == "init" else 0):
            raise UserError(f"--{name} must be >= {1 if name == 'init' else 0}, got {v}")
    command_line = portable_command(["dyret", *sys.argv[1:]])
    if args.resume:
        given = [f"--{n}" for n in ("config", "out", "evals", "init", "seed") if getattr(args, n) is not None]
        if given:
            raise UserError(f"--resume continues a run with its own settings; drop {', '.join(given)}")
        cfg, out = None, Path(args.resume)
        if not out.is_dir():
            raise UserError(f"--resume {out}: no such run directory")
    else:
        cfg = load_config(args.config or DEFAULT_CONFIG, evals=args.evals, init=args.init, seed=args.seed)
        out = Path(args.out) if args.out else Path("runs") / f"evolve-{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    t0 = time.perf_counter()
    res = run_evolution(cfg, out, workers=args.workers, dask_address=args.dask, resume=bool(args.resume),
                        progress=not args.no_progress, snapshot_every=args.snapshot_every, rrd=args.rrd,
                        command_line=command_line)
    wall = time.perf_counter() - t0
    last = res.metrics[-1]
    walk = ~res.archive.fallen
    tr, sp = res.archive.turn_rate[walk], res.archive.speed[walk]
    span = (f"turn rate {tr.min():+.2f}..{tr.max():+.2f} rad/s, speed {sp.min():+.3f}..{sp.max():+.3f} m/s"
            if walk.any() else "no walking gait")
    print(f"{res.config.name}: {last['evals']} evaluations, generation {last['generation']}, {wall:.0f} s; "
          f"{int(last['walking'])} cells with a walking gait (coverage {last['coverage']:.1%}, precision "
          f"{last['precision']:.3f}, reliability {last['reliability']:.3f}); {span}")
    print(f"run directory: {res.out_dir}")
    return 0
