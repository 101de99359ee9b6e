"""Could the runtime fill the gaps between a library's gaits by holding a mix of two, or by slowing one?

docs/runtime.md, "Round 5" rests on these numbers. Every gait of a library shares the controller's phases,
duty and offsets and differs in amplitudes, so a mix of two gaits at one phase is the gait with the mean
amplitudes, and slowing the gait clock is the gait with a longer period. Both are walked here 10 s from
rest, as the library's own evaluation walks a gait, on each scenario's robot:

- "blends": per command of the benchmark, the best of every pair of gaits labelled in the timelines'
  region mixed at 1/4, 1/2 and 3/4 (the best blend), against the best single gait (the floor);
- "between": per gait and its label neighbour, whether every mix lies near the straight line from one
  gait's behaviour to the other's (a blend is a usable actuator only if it does);
- "proportional": whether a gait clock slowed to 0.85, 0.7 and 0.55 of its rate does about that share of
  what the gait does.

    python benchmarks/study_blends.py [--scenarios nominal,short-leg] [--library PATH]

About 3 minutes per scenario on one core (about 1 900 evaluations each).
"""

from __future__ import annotations

import itertools

import numpy as np

WEIGHTS = (0.25, 0.5, 0.75)
RATES = (1.0, 0.85, 0.7, 0.55)


def _region(lib) -> list[int]:
    """The gaits labelled where the timelines command (|turn rate| < 0.8 rad/s, speed -0.06..0.26 m/s)."""
    return [i for i, p in enumerate(lib.primitives) if -0.8 < p.turn_rate < 0.8 and -0.06 < p.speed < 0.26]


def _between(a: np.ndarray, b: np.ndarray, mixes: np.ndarray, weights) -> bool:
    """Whether each mix of a and b lies within half the pair's distance of where a straight line from a to
    b puts it (score units): what a controller that sets the weight from the two gaits has to assume."""
    d = b - a
    want = a + np.asarray(weights)[:, None] * d
    return bool(np.all(np.abs(mixes - want).sum(axis=1) <= 0.5 * np.abs(d).sum()))


def _proportional(full: np.ndarray, slowed: np.ndarray, rates) -> bool:
    """Whether a gait slowed to rate r does about r times what it does at full rate: every rate within
    half the change that proportion predicts at the slowest rate (score units)."""
    r = np.asarray(rates)[:, None]
    tol = 0.5 * (1 - float(r.min())) * np.abs(full).sum()
    return bool(np.all(np.abs(slowed - r * full).sum(axis=1) <= tol))


def study(lib, scenario) -> dict:
    from dyretkit.evaluate.evaluator import evaluate_params
    from dyretkit.lab import compare as C

    prims = lib.primitives
    idx = _region(lib)
    pairs = list(itertools.combinations(idx, 2))
    params = [prims[i].params for i in idx]
    params += [(1 - w) * prims[i].params + w * prims[j].params for i, j in pairs for w in WEIGHTS]
    slowed = []
    for i in idx:
        for r in RATES[1:]:
            q = prims[i].params.copy()
            q[4] = q[4] / r  # the period row (gait.spline.PERIOD)
            slowed.append(q)
    params += slowed
    batch = np.stack(params)
    v = None if scenario.is_nominal else [scenario.variation] * len(batch)
    res = evaluate_params(batch, lib.evaluation_config(), v)
    up = ~np.asarray(res.fallen, dtype=bool)
    beh = np.stack([res.speed, res.turn_rate], axis=1)
    scripts = C.comparison_scripts()
    cmds = np.array(C.commands_of(scripts))
    scale = np.asarray(C.SCORE_SCALE)
    n, nb = len(idx), len(pairs) * len(WEIGHTS)
    err = np.abs(beh[None, :, :] - cmds[:, None, :]) / scale
    err = np.where(up[None, :], err.sum(axis=2), np.inf)
    single = {C._key(c): float(e) for c, e in zip(cmds, err[:, :n].min(axis=1), strict=True)}
    blend = {C._key(c): float(e) for c, e in zip(cmds, err[:, :n + nb].min(axis=1), strict=True)}
    # neighbours: each gait and its nearest label (normalised by the score's scale)
    labels = np.array([[prims[i].speed, prims[i].turn_rate] for i in idx]) / scale
    mono = []
    for a in range(n if n >= 2 else 0):  # a gait needs a neighbour to be mixed with
        d = np.abs(labels - labels[a]).sum(axis=1)
        d[a] = np.inf
        b = int(np.argmin(d))
        k = pairs.index((idx[min(a, b)], idx[max(a, b)]))
        lo, hi = (a, b) if a < b else (b, a)
        mixes = beh[n + k * len(WEIGHTS): n + (k + 1) * len(WEIGHTS)] / scale
        mono.append(_between(beh[lo] / scale, beh[hi] / scale, mixes, WEIGHTS))
    clock = []
    for a in range(n):
        s0 = n + nb + a * (len(RATES) - 1)
        clock.append(_proportional(beh[a] / scale, beh[s0:s0 + len(RATES) - 1] / scale, RATES[1:]))
    return {"gaits": n, "floor": C.floor_score(single, scripts), "best_blend": C.floor_score(blend, scripts),
            "neighbour_blends_between": f"{sum(mono)} of {len(mono)}",
            "slowed_clock_proportional": f"{sum(clock)} of {len(clock)}", "falls": int((~up).sum())}


COLUMNS = ["scenario", "gaits in the region", "floor (best gait)", "best blend of two",
           "neighbour blends near the line between", "slowed clock proportional", "falls"]


def row(lib, sc) -> list[str]:
    from dyretkit.lab.compare import fmt4

    r = study(lib, sc)
    return [sc.name, str(r["gaits"]), fmt4(r["floor"]), fmt4(r["best_blend"]), r["neighbour_blends_between"],
            r["slowed_clock_proportional"], str(r["falls"])]


def main(argv: list[str] | None = None) -> int:
    from dyretkit.lab.compare import scenario_study

    return scenario_study(argv, __doc__, "nominal,short-leg,low-friction,payload", COLUMNS, row)


if __name__ == "__main__":
    raise SystemExit(main())
