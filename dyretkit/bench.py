"""`dyret bench …`: speed figures, printed with their baseline (never asserted in tests).

`dyret bench eval` measures our evaluator against the raw engine on the same model and core count.
Other stages add their benchmarks through `register_bench(bench_subparsers)` in the modules listed in
BENCH_MODULES.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from dyretkit.procutil import worker_count

if TYPE_CHECKING:
    from dyretkit.robot.variation import Variation

BENCH_MODULES: list[str] = ["dyretkit.lab.bench", "dyretkit.lab.estimate_bench", "dyretkit.can.bench",
                            "dyretkit.record.bench", "dyretkit.bus.bench", "dyretkit.remote.bench"]


def raw_step_rate(params: np.ndarray, duration_s: float, threads: int = 1,
                  variations: Sequence[Variation] | None = None) -> float:
    """Steps/s of bare `mj_step` in a C loop (one `mujoco.rollout` call, no chunks, no scoring) on the
    same model (with `variations`: the same varied model per row) with the same gaits' controls: the
    ceiling of any evaluator for this work."""
    import mujoco
    from mujoco import rollout

    from dyretkit.gait import setpoints
    from dyretkit.robot.build import build_model, rest_data
    from dyretkit.robot.variation import vary_model

    model = build_model()
    models = model if variations is None else [vary_model(model, v) for v in variations]
    d0 = rest_data(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d0, s0, spec)
    nstep = int(round(duration_s / model.opt.timestep))
    ctrl = setpoints(params, np.arange(nstep) * model.opt.timestep)
    datas = [mujoco.MjData(model) for _ in range(threads)]
    state0 = np.tile(s0, (len(params), 1))
    with rollout.Rollout(nthread=threads) as r:
        r.rollout(model, datas, state0[:threads], ctrl[:threads, :50], nstep=50)  # start the pool
        t0 = time.perf_counter()
        r.rollout(models, datas, state0, ctrl, nstep=nstep)
        el = time.perf_counter() - t0
    return len(params) * nstep / el


def _python_step_rate(seconds: float = 1.0) -> float:
    import mujoco

    from dyretkit.robot.build import build_model, rest_data

    model = build_model()
    data = rest_data(model)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(500):
            mujoco.mj_step(model, data)
        n += 500
    return n / (time.perf_counter() - t0)


def _median_of(reps: list[dict]) -> dict:
    """Per figure, the median over repeats (and the spread, so a reader sees how noisy the machine was)."""
    out: dict = {}
    for k in reps[0]:
        vals = [r[k] for r in reps]
        out[k] = float(np.median(vals))
        out[f"{k}_range"] = [float(min(vals)), float(max(vals))]
    return out


def bench_eval(n: int = 100, workers: int | None = None, seed: int = 0, repeats: int = 3) -> dict:
    """Non-falling gaits (so every evaluation runs its full 10 s) on 1 and N workers, the raw engine on
    1 and N threads, and the cost of falls with early termination. Every figure is the median of `repeats`
    interleaved repeats (evaluator 1, raw 1, evaluator N, raw N, ...), so a load change on a shared machine
    hits all of them alike; ratios are formed within a repeat, then their median taken."""
    from dyretkit.evaluate import EvalConfig, EvalResult, Evaluator
    from dyretkit.gait import builtin_layout

    workers = worker_count(workers)
    cfg = EvalConfig()
    layout = builtin_layout("simple")
    rng = np.random.default_rng(seed)
    genes = 0.5 + 0.3 * (rng.random((n, 3)) - 0.5)  # mild gaits: none fall, full-length evaluations
    params = layout.params(genes)

    def run(ev: Evaluator) -> tuple[float, float, EvalResult]:
        t0 = time.perf_counter()
        res = ev.evaluate(params)
        return time.perf_counter() - t0, float(res.steps.sum()), res

    reps = []
    with Evaluator(cfg, workers=1) as ev1, Evaluator(cfg, workers=workers) as evn:
        for ev in (ev1, evn):
            ev.warm_up()
            ev.evaluate(params[: max(2, ev.workers)])
        for _ in range(max(1, repeats)):
            el1, steps1, res1 = run(ev1)
            raw1 = raw_step_rate(params, cfg.duration_s, threads=1)
            rep = {"evals_per_s_1": n / el1, "steps_per_s_1": steps1 / el1, "raw_steps_per_s_1": raw1,
                   "ratio_to_raw_1": (steps1 / el1) / raw1}
            if workers > 1:
                eln, stepsn, _ = run(evn)
                rawn = raw_step_rate(params, cfg.duration_s, threads=workers)
                rep.update({"evals_per_s": n / eln, "steps_per_s": stepsn / eln, "raw_steps_per_s": rawn,
                            "ratio_to_raw": (stepsn / eln) / rawn, "speedup": el1 / eln})
            else:
                rep.update({"evals_per_s": rep["evals_per_s_1"], "steps_per_s": rep["steps_per_s_1"],
                            "raw_steps_per_s": raw1, "ratio_to_raw": rep["ratio_to_raw_1"], "speedup": 1.0})
            reps.append(rep)
    out = {"workers": workers, "evaluations": n, "repeats": len(reps), "fallen": int(res1.fallen.sum()),
           **_median_of(reps), "python_mj_step_per_s": _python_step_rate()}
    # early termination: random complex genomes, some of which fall
    complex_ = builtin_layout("complex")
    pc = complex_.params(np.random.default_rng(seed + 1).random((n, 12)))
    with Evaluator(cfg, workers=1) as ev:
        t0 = time.perf_counter()
        rc = ev.evaluate(pc)
        elc = time.perf_counter() - t0
    fallen = rc.fallen
    full = int(round(cfg.duration_s / 0.002))
    out["early_termination"] = {
        "evaluations": n,
        "fallen": int(fallen.sum()),
        "mean_steps_fallen": float(rc.steps[fallen].mean()) if fallen.any() else None,
        "full_steps": full,
        "cost_of_a_fall_vs_full": float(rc.steps[fallen].mean() / full) if fallen.any() else None,
        "steps_saved_share": float(1.0 - rc.steps.sum() / (n * full)),
        "seconds": elc,
    }
    return out


def bench_robust(n: int = 50, workers: int | None = None, seed: int = 0, repeats: int = 3,
                 config: str = "quick") -> dict:
    """Robust evaluation (the config's scenarios, all of them) against the raw engine rolling out the same
    varied models with the same controls, and against the nominal evaluation of the same genomes: medians
    of `repeats` interleaved repeats, ratios within a repeat."""
    from dyretkit.evaluate import Evaluator
    from dyretkit.evaluate.robust import scenarios_of
    from dyretkit.evolve.config import load_config
    from dyretkit.gait import builtin_layout

    workers = worker_count(workers)
    cfg = load_config(config).eval
    nominal = type(cfg)(**{**cfg.to_dict(), "scenarios": 1})
    layout = builtin_layout("simple")
    genes = 0.5 + 0.3 * (np.random.default_rng(seed).random((n, 3)) - 0.5)
    params = layout.params(genes)
    k = cfg.scenarios
    variations = [v for p in params for v in scenarios_of(p, cfg, range(k))]
    rows = np.repeat(params, k, axis=0)
    reps = []
    with Evaluator(cfg, workers=workers) as ev, Evaluator(nominal, workers=workers) as evn:
        for e in (ev, evn):
            e.warm_up()
            e.evaluate(params[:workers])
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            res = ev.evaluate(params)
            el = time.perf_counter() - t0
            raw = raw_step_rate(rows, cfg.duration_s, threads=workers, variations=variations)
            t0 = time.perf_counter()
            nres = evn.evaluate(params)
            eln = time.perf_counter() - t0
            steps = float(res.steps.sum())
            reps.append({"robust_evals_per_s": n / el, "robust_steps_per_s": steps / el, "raw_steps_per_s": raw,
                         "ratio_to_raw": steps / el / raw, "nominal_evals_per_s": n / eln,
                         "cost_vs_nominal": el / eln, "steps_vs_nominal": steps / float(nres.steps.sum())})
    return {"config": config, "scenarios": k, "workers": workers, "genomes": n, "repeats": len(reps),
            "fallen": int(res.fallen.sum()), **_median_of(reps)}


def cmd_bench_robust(args: argparse.Namespace) -> int:
    """`dyret bench robust`: print (or `--json`) robust evaluation against the raw engine and nominal."""
    r = bench_robust(n=args.n, workers=args.workers, repeats=args.repeats, config=args.config)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    w = r["workers"]
    print(f"robust evaluation ({r['scenarios']} scenarios, {w} workers): {r['robust_evals_per_s']:7.2f} genomes/s  "
          f"{r['robust_steps_per_s']:9.0f} steps/s")
    print(f"raw engine, same varied models, {w} threads: {r['raw_steps_per_s']:9.0f} steps/s   "
          f"ratio {r['ratio_to_raw']:.3f} (range {r['ratio_to_raw_range'][0]:.3f}-{r['ratio_to_raw_range'][1]:.3f})")
    print(f"nominal evaluation, same genomes: {r['nominal_evals_per_s']:7.2f} genomes/s; robust costs "
          f"{r['cost_vs_nominal']:.2f}x its time for {r['steps_vs_nominal']:.2f}x its steps")
    print(f"medians of {r['repeats']} interleaved repeats")
    return 0


def cmd_bench_eval(args: argparse.Namespace) -> int:
    """`dyret bench eval`: print (or `--json`) the evaluator against the raw engine."""
    r = bench_eval(n=args.n, workers=args.workers, repeats=args.repeats)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"evaluator, 1 worker : {r['evals_per_s_1']:7.2f} evals/s  {r['steps_per_s_1']:9.0f} steps/s")
    print(f"raw mj_step, 1 thread: {'':16s}{r['raw_steps_per_s_1']:9.0f} steps/s   ratio {r['ratio_to_raw_1']:.3f}")
    if r["workers"] > 1:
        print(f"evaluator, {r['workers']} workers: {r['evals_per_s']:7.2f} evals/s  {r['steps_per_s']:9.0f} steps/s")
        print(f"raw engine, {r['workers']} threads:{'':17s}{r['raw_steps_per_s']:9.0f} steps/s   "
              f"ratio {r['ratio_to_raw']:.3f}")
        print(f"speed-up 1 -> {r['workers']} workers: {r['speedup']:.2f}x")
    print(f"python mj_step loop : {'':17s}{r['python_mj_step_per_s']:9.0f} steps/s (for reference)")
    print(f"(medians of {r['repeats']} interleaved repeats; 2-worker ratio ranged "
          f"{r['ratio_to_raw_range'][0]:.2f}-{r['ratio_to_raw_range'][1]:.2f})")
    e = r["early_termination"]
    if e["fallen"]:
        print(f"early termination   : {e['fallen']}/{e['evaluations']} random complex gaits fell; a fall cost "
              f"{e['cost_of_a_fall_vs_full']:.2f} of a full evaluation; {e['steps_saved_share']:.1%} of steps saved")
    else:
        print("early termination   : no random complex gait fell in this sample")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add `dyret bench` and its benchmarks to the CLI; each stage's own benchmark registers itself from its
    module."""
    b = sub.add_parser("bench", help="benchmarks: speed figures with their baselines")
    bsub = b.add_subparsers(dest="bench", metavar="BENCH", parser_class=type(b))
    e = bsub.add_parser("eval", help="evaluator vs raw mj_step on the same model and core count")
    e.add_argument("--n", type=int, default=100, help="evaluations per measurement (default 100: one generation)")
    e.add_argument("--workers", type=int, default=None, help="N for the 1 -> N speed-up (default: all cores)")
    e.add_argument("--repeats", type=int, default=3, help="interleaved repeats; figures are medians (default 3)")
    e.add_argument("--json", action="store_true", help="print the result as one JSON object")
    e.set_defaults(func=cmd_bench_eval)
    r = bsub.add_parser("robust", help="robust evaluation vs the raw engine on the same varied models, and vs nominal")
    r.add_argument("--n", type=int, default=50, help="genomes per measurement (default 50)")
    r.add_argument("--workers", type=int, default=None, help="default: all cores")
    r.add_argument("--repeats", type=int, default=3, help="interleaved repeats; figures are medians (default 3)")
    r.add_argument("--config", default="quick", help="evolve config whose eval section is measured")
    r.add_argument("--json", action="store_true", help="print the result as one JSON object")
    r.set_defaults(func=cmd_bench_robust)
    for name in BENCH_MODULES:
        importlib.import_module(name).register_bench(bsub)
    b.set_defaults(func=lambda a: (b.print_help(), 2)[1])
