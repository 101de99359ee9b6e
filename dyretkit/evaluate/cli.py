"""`dyret evaluate`: one genome, its fitness and descriptors, from the command line.
`dyret study`: the sampling study of random genomes per layout (docs/sampling-study.md)."""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Iterator

import numpy as np

from dyretkit.cliargs import positive_float, positive_int, seed
from dyretkit.errors import UserError
from dyretkit.evaluate.config import EvalConfig


def _parse_genes(text: str) -> np.ndarray:
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UserError(f"--genes: '{text}' is not a comma-separated list of numbers") from None
    return np.array(values)


@contextlib.contextmanager
def _model_override(path: str | None) -> Iterator[None]:
    """--model FILE: evaluate on another MJCF (with the same joints and sensors), for this command only: the
    shared robot metadata points back at DyRET's own model afterwards, however the evaluation ended (a
    refused model used to stay in force for every later command of the process)."""
    if path is None:
        yield
        return
    from pathlib import Path

    from dyretkit.robot import build as build_mod
    from dyretkit.robot import metadata as meta_mod

    p = Path(path)
    if not p.is_file():
        raise UserError(f"--model: {p}: model file not found")
    meta = meta_mod.load_meta()
    own = meta.mjcf
    object.__setattr__(meta, "mjcf", p.resolve())
    build_mod._build_cached.cache_clear()
    try:
        yield
    finally:
        object.__setattr__(meta, "mjcf", own)
        build_mod._build_cached.cache_clear()


def cmd_evaluate(args: argparse.Namespace) -> int:
    """`dyret evaluate`: one genome in MuJoCo, the numbers the evolution would record for it (a quick check of
    a gait by hand, before or after a run)."""
    from dyretkit.evaluate.evaluator import evaluate_params
    from dyretkit.gait import builtin_layout

    layout = builtin_layout(args.layout)
    genes = layout.check_genes(_parse_genes(args.genes), where="--genes")
    cfg = EvalConfig(duration_s=args.duration)
    cfg.validate("--duration")
    with _model_override(args.model):
        res = evaluate_params(layout.params(genes)[None], cfg)
    row = res.row(0)
    out = {
        "layout": layout.name,
        "genes": genes.tolist(),
        "fitness": row["fitness"],
        "normalized_fitness": row["normalized_fitness"],
        "fallen": row["fallen"],
        "time_upright": row["time_upright"],
        "turn_rate": row["turn_rate"],
        "speed": row["speed"],
        "sm": row["sm"],
    }
    if args.json:
        print(json.dumps(out))
    else:
        state = f"FELL after {row['time_upright']:.2f} s" if row["fallen"] else f"upright {row['time_upright']:.2f} s"
        print(f"layout            {layout.name} {', '.join(f'{g:g}' for g in genes)}")
        print(f"fitness           {row['fitness']:.6f}  (normalised {row['normalized_fitness']:.4f})")
        print(f"turn rate         {row['turn_rate']:+.4f} rad/s")
        print(f"forward speed     {row['speed']:+.4f} m/s")
        print(f"stability SM      {row['sm']:.5f}  (C = {cfg.stability_c})")
        print(f"state             {state}")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    """`dyret study`: random genomes per layout, to see how often each falls and what spans of turn rate and
    speed it reaches (docs/sampling-study.md)."""
    from dyretkit.evaluate.study import run_study

    if args.n < 1:
        raise UserError("--n must be at least 1")
    layouts = [s.strip() for s in args.layouts.split(",") if s.strip()]
    report = run_study(layouts, n=args.n, seed=args.seed, workers=args.workers, duration_s=args.duration)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for name, r in report["layouts"].items():
            print(f"{name:8s} non-fallen {r['non_fallen_share']:.3f}  "
                  f"turn p1..p99 [{r['turn_rate_p'][0]:+.3f}, {r['turn_rate_p'][-1]:+.3f}] rad/s  "
                  f"speed p1..p99 [{r['speed_p'][0]:+.3f}, {r['speed_p'][-1]:+.3f}] m/s  "
                  f"SM p95 {r['sm_p'][3]:.4f}  precision {r['precision']:.3f}  coverage {r['coverage']:.3f}")
        print(f"{report['evaluations']} evaluations in {report['seconds']:.1f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `dyret evaluate` and `dyret study`."""
    p = sub.add_parser("evaluate", help="evaluate one genome in MuJoCo: fitness, descriptors, fall")
    p.add_argument("--layout", default="simple", help="simple | medium | complex (default simple)")
    p.add_argument("--genes", required=True, help="comma-separated genes in [0, 1], e.g. 0.5,0.5,0.5")
    p.add_argument("--duration", type=positive_float, default=10.0, help="simulated seconds (default 10)")
    p.add_argument("--model", default=None, help="another MJCF file with DyRET's joints and sensors")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("study", help="sampling study: random genomes per layout (falls, descriptor spans, SM)")
    s.add_argument("--layouts", default="simple,medium,complex",
                   help="comma-separated layouts to sample (default simple,medium,complex)")
    s.add_argument("--n", type=positive_int, default=500, help="random genomes per layout (default 500)")
    s.add_argument("--seed", type=seed, default=0, help="random seed of the genomes (default 0)")
    s.add_argument("--workers", type=positive_int, default=None, help="worker processes (default: all cores)")
    s.add_argument("--duration", type=positive_float, default=10.0,
                   help="simulated seconds per genome (default 10)")
    s.add_argument("--json", action="store_true", help="one JSON object on stdout")
    s.set_defaults(func=cmd_study)
