"""Do a library's labels hold again on a robot the runtime has levelled?

docs/decisions/0014-level-the-robot-before-walking.md rests on these numbers. Per scenario, the runtime (with adaptation, so with
levelling) stands on the scenario's loopback robot until it is level; then every gait of the library is
walked 10 s from rest, as the library's own evaluation (and `--reach`) walks it, once as
the library stores it and once with the levelled heights' offsets added (what the runtime sends):

- "label error": the mean over those gaits of |achieved - label| in score units (speed over 0.6 m/s,
  turn rate over 2 rad/s), the distance between what a gait does here and what selection assumes;
- "floor": the best single gait per benchmark command, scored as the benchmark scores (the bound a
  selector of single gaits started from rest meets).

    python benchmarks/study_levelling.py [--scenarios nominal,short-leg] [--library PATH]

About 15 s per scenario on one core (half that where levelling moves nothing).
"""

from __future__ import annotations

import numpy as np


def levelled(lib, scenario) -> tuple[np.ndarray, np.ndarray, int]:
    """The leg heights (mm) and joint offsets (rad) the runtime finds standing on the scenario's robot."""
    from dyretkit.lab.scenario import loopback_bus
    from dyretkit.runtime import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime

    rt = Runtime(lib, loopback_bus(None if scenario.is_nominal else scenario), RuntimeConfig(adapt=True))
    with rt:
        while rt.leveller is not None and rt.leveller.pending:
            rt.step()
    assert rt.leveller is not None
    return rt.leveller.heights.copy(), rt.leveller.offsets(), rt.leveller.readings


def study(lib, scenario) -> dict:
    from dyretkit.evaluate.evaluator import evaluate_params
    from dyretkit.gait.spline import OFFSET
    from dyretkit.lab import compare as C

    heights, offsets, readings = levelled(lib, scenario)
    idx = list(range(len(lib.primitives)))  # every gait, as `dyret bench adaptation --reach` walks them
    plain = np.stack([lib.primitives[i].params for i in idx])
    shifted = plain.copy()
    shifted[:, OFFSET] += offsets
    labels = np.array([[lib.primitives[i].speed, lib.primitives[i].turn_rate] for i in idx])
    scale = np.asarray(C.SCORE_SCALE)
    scripts = C.comparison_scripts()
    cmds = np.array(C.commands_of(scripts))
    out: dict = {"heights_mm": np.round(heights, 1).tolist(), "readings": readings, "gaits": len(idx)}
    for name, batch in (("as stored", plain), ("levelled", shifted)):
        if name == "levelled" and np.array_equal(shifted, plain):
            # levelling moved nothing (the nominal robot): the same parameters walk the same (a genome's
            # result is a function of its parameters, docs/evaluation.md), so they are not walked again
            out[name] = dict(out["as stored"])
            continue
        v = None if scenario.is_nominal else [scenario.variation] * len(batch)
        res = evaluate_params(batch, lib.evaluation_config(), v)
        up = ~np.asarray(res.fallen, dtype=bool)
        beh = np.stack([res.speed, res.turn_rate], axis=1)
        err = np.where(up[None, :], (np.abs(beh[None] - cmds[:, None]) / scale).sum(axis=2), np.inf)
        floors = {C._key(c): float(e) for c, e in zip(cmds, err.min(axis=1), strict=True)}
        out[name] = {"label_error": float((np.abs(beh - labels) / scale).sum(axis=1)[up].mean()),
                     "floor": C.floor_score(floors, scripts), "falls": int((~up).sum())}
    return out


COLUMNS = ["scenario", "leg heights fl / fr / bl / br (mm)", "readings", "label error as stored", "levelled",
           "floor as stored", "levelled", "falls (stored / levelled)"]


def row(lib, sc) -> list[str]:
    from dyretkit.lab.compare import fmt4

    r = study(lib, sc)
    s, lv = r["as stored"], r["levelled"]
    return [sc.name, " / ".join(f"{h:+.1f}" for h in r["heights_mm"]), str(r["readings"]),
            f"{s['label_error']:.3f}", f"{lv['label_error']:.3f}", fmt4(s["floor"]), fmt4(lv["floor"]),
            f"{s['falls']} / {lv['falls']}"]


def main(argv: list[str] | None = None) -> int:
    from dyretkit.lab.compare import scenario_study

    return scenario_study(argv, __doc__, "nominal,low-friction,weak-servos,weak-knee,blocked-servo,short-leg,payload",
                          COLUMNS, row)


if __name__ == "__main__":
    raise SystemExit(main())
