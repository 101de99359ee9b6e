"""One run of an experiment, in its own process: `python -m dyretkit.experiment.child ...`.

A process per run (rather than a thread) so that a run that crashes, or is killed, takes nothing else with
it, and so that the parent can stop a run's whole process group (its evaluator workers too) on Ctrl-C.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys

from dyretkit.errors import UserError


def main(argv: list[str] | None = None) -> int:
    """One run of an experiment in its own process (`python -m dyretkit.experiment.child`), started by the
    runner: a process per run confines a crash or a kill to that run, and the runner stops it with SIGINT,
    after which the run resumes from its last checkpoint (exit 130)."""
    # the parent stops a run with SIGINT; a parent started in the background (`cmd &`, nohup) has SIGINT
    # ignored, and that disposition would be inherited: take the default handler back
    signal.signal(signal.SIGINT, signal.default_int_handler)
    p = argparse.ArgumentParser(prog="dyretkit.experiment.child")
    p.add_argument("--config", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--evals", type=int)
    p.add_argument("--init", type=int)
    p.add_argument("--workers", type=int)
    p.add_argument("--dask")
    p.add_argument("--snapshot-every", type=int, default=1)
    p.add_argument("--resume", action="store_true")
    args = p.parse_args(argv)
    raw = sys.argv[1:] if argv is None else argv
    command_line = shlex.join([sys.executable, "-m", "dyretkit.experiment.child", *raw])
    from dyretkit.evolve import load_config, run_evolution

    try:
        cfg = load_config(args.config, evals=args.evals, init=args.init, seed=args.seed)
        res = run_evolution(cfg, args.out, workers=args.workers, dask_address=args.dask, resume=args.resume,
                            progress=False, snapshot_every=args.snapshot_every,
                            command_line=command_line)
    except UserError as exc:
        sys.stderr.write(f"dyret: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("dyret: run interrupted (resumable)\n")
        return 130
    print(f"run complete: {res.out_dir}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
