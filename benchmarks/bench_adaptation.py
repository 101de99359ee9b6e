"""Adaptation vs open and closed loop over the compare timelines x the shipped scenarios (issue 13).

For each scenario (and the nominal robot): adaptation first walks 30 s (`compare.WARMUP`) on that
robot, then every timeline starts from a copy of what it learned (as a second run loading the saved
file would); open and closed loop walk the timelines as they are (they keep nothing between runs).
Lockstep loopback runs: every number is exactly reproducible. Prints the tables in docs/runtime.md.

    python benchmarks/bench_adaptation.py [--library PATH] [--scenarios a,b] [--timelines 0,7] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def bench(library, scenarios, timelines=None) -> dict:
    from dyretkit.runtime.compare import MODES, compare, comparison_scripts, warmed_up
    from dyretkit.runtime.scenario import load_scenario

    scripts = comparison_scripts()
    if timelines is not None:
        scripts = [scripts[i] for i in timelines]
    out = {}
    for name in scenarios:
        t0 = time.perf_counter()
        sc = load_scenario(name)
        learned, warm_falls = warmed_up(library, sc)
        rows = compare(library, scripts, sc, MODES, learned)
        mean = {m: sum(r[m] for r in rows) / len(rows) for m in MODES}
        falls = {m: sum(r["falls_by_mode"][m] for r in rows) for m in MODES}
        out[name] = {"rows": rows, "mean": mean, "falls": falls, "warmup_falls": warm_falls,
                     "warmup_samples": sum(o["n"] for o in learned["observations"]),
                     "seconds": time.perf_counter() - t0}
        print(f"{name}: " + ", ".join(f"{m} {mean[m]:.4f} ({falls[m]} falls)" for m in MODES)
              + f", warm-up falls {warm_falls}, {out[name]['seconds']:.0f} s", file=sys.stderr, flush=True)
    return out


def gp_costs(library, sizes=(10, 30, 100, 291), reps: int = 30) -> list[dict]:
    """Per update and per query, microseconds (median of `reps`): the numpy exact GP the runtime uses
    vs scikit-learn's GaussianProcessRegressor with the same fixed kernel (no hyper-parameter search),
    with `m` observed primitives of the library's N. An update recomputes the posterior of every
    primitive (sklearn: fit + predict with std); a query is the selection over all N."""
    import numpy as np
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    from dyretkit.runtime.adaptation import Adaptation, _blas_controller
    from dyretkit.runtime.selection import Selector

    sel = Selector(library)
    rng = np.random.default_rng(0)
    rows = []
    for m in sizes:
        m = min(m, len(library.primitives))
        a = Adaptation.for_selector(sel)
        for i in rng.choice(len(library.primitives), m, replace=False):
            a.gp.add(int(i), rng.normal(0, 0.05, 2))
        cfg, gp = a.cfg, a.gp
        times = {"numpy_update": [], "numpy_query": [], "sklearn_update": [], "sklearn_query": []}
        idx = gp.observed()
        for k in range(reps):
            t = time.perf_counter_ns()
            gp.refresh()
            times["numpy_update"].append(time.perf_counter_ns() - t)
            a._cache = None
            t = time.perf_counter_ns()
            a.choose(np.array([0.5, 0.55 + 1e-4 * k]), None, 0.1)
            times["numpy_query"].append(time.perf_counter_ns() - t)
            t = time.perf_counter_ns()
            models = []
            limit = _blas_controller().limit(limits=1, user_api="blas")  # the same footing as refresh()
            for axis in range(2):
                s = gp.prior_std[:, axis]
                y = gp.sum[idx, axis] / gp.count[idx] / s[idx]
                kern = RBF(cfg.length_scale, "fixed") + ConstantKernel(cfg.shared, "fixed")
                r = GaussianProcessRegressor(kern, alpha=cfg.noise_std ** 2 / s[idx] ** 2, optimizer=None)
                models.append(r.fit(gp.points[idx], y))
                r.predict(gp.points, return_std=True)
            limit.restore_original_limits()
            times["sklearn_update"].append(time.perf_counter_ns() - t)
            t = time.perf_counter_ns()
            with _blas_controller().limit(limits=1, user_api="blas"):
                for r in models:
                    r.predict(gp.points, return_std=True)
            times["sklearn_query"].append(time.perf_counter_ns() - t)
        # best of `reps`: the CPU cost without preemption (the machine is shared); the median as well
        rows.append({"observed": m, "primitives": len(library.primitives),
                     **{k: float(np.min(v)) / 1e3 for k, v in times.items()},
                     **{k + "_median": float(np.median(v)) / 1e3 for k, v in times.items()}})
    return rows


def table(out: dict) -> str:
    nominal = out.get("nominal", {}).get("mean", {}).get("adapt")
    lines = ["| scenario | open loop | closed loop | adaptation | adaptation / its nominal | falls (o / c / a) |",
             "|---|---|---|---|---|---|"]
    for name, r in out.items():
        m, f = r["mean"], r["falls"]
        ratio = f"{m['adapt'] / nominal:.2f}x" if nominal else "-"
        lines.append(f"| {name} | {m['open']:.4f} | {m['closed']:.4f} | {m['adapt']:.4f} | {ratio} | "
                     f"{f['open']} / {f['closed']} / {f['adapt'] + r['warmup_falls']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from dyretkit.library.loader import default_library_dir, load_library
    from dyretkit.runtime.scenario import shipped_scenarios

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--library", default=None)
    ap.add_argument("--scenarios", default=None, help="comma-separated (default: nominal + every shipped one)")
    ap.add_argument("--timelines", default=None, help="indices into compare's runs (default: all ten)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--gp", action="store_true", help="only the GP cost: numpy vs scikit-learn per update/query")
    a = ap.parse_args(argv)
    lib = load_library(a.library or default_library_dir())
    if a.gp:
        print("| observed | numpy update | numpy query | sklearn update | sklearn query (predict only) |"
              "  us, best of 30 (median)")
        print("|---|---|---|---|---|")
        for r in gp_costs(lib):
            print(f"| {r['observed']} of {r['primitives']} | {r['numpy_update']:.0f} ({r['numpy_update_median']:.0f}) "
                  f"| {r['numpy_query']:.0f} ({r['numpy_query_median']:.0f}) | {r['sklearn_update']:.0f} "
                  f"({r['sklearn_update_median']:.0f}) | {r['sklearn_query']:.0f} ({r['sklearn_query_median']:.0f}) |")
        return 0
    names = a.scenarios.split(",") if a.scenarios else ["nominal", *shipped_scenarios()]
    tl = [int(x) for x in a.timelines.split(",")] if a.timelines else None
    out = bench(lib, names, tl)
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        print(table(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
