"""Closed loop against adaptation, command by command, on `dyret bench adaptation`'s drawn timelines.

Decision 0023 rests on these tables: the 30 s warm-up, then timelines 7-9 of `--seed S` (the three drawn
ones), both modes, lockstep, scored on the truth by default, every segment side by side with the gaits
walked (in order), its switches and its normalised error. `--runtime '{"adapt_cycle_switch": false}'` and
`--adapt '{"pin": true}'` change adaptation's settings (the closed loop keeps its own); `--settle S` scores
every hold from S s on (default: the benchmark's whole-cycle rule, `compare.whole_cycle_settle_s`);
`--start S` makes every run stand S s before the first command (the closed loop with its walk started out of
step with the commands). About 20-60 s per seed and scenario on this two-core machine.

    python benchmarks/study_segments.py --seeds 12,13 --scenario nominal
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time


def main(argv: list[str] | None = None) -> int:
    import dyretkit.runtime.adaptation as A
    from dyretkit.lab import compare as C
    from dyretkit.lab.scenario import load_scenario
    from dyretkit.library.loader import default_library_dir, load_library
    from dyretkit.runtime import RuntimeConfig
    from dyretkit.runtime.script import parse_script

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="12")
    p.add_argument("--scenario", default="nominal")
    p.add_argument("--modes", default="closed,adapt")
    p.add_argument("--state", default="truth")
    p.add_argument("--library", default=None)
    p.add_argument("--adapt", default="{}", help="AdaptConfig fields (JSON)")
    p.add_argument("--runtime", default="{}", help="RuntimeConfig fields for adaptation's runs (JSON)")
    p.add_argument("--settle", type=float, default=None)
    p.add_argument("--start", type=float, default=0.0)
    a = p.parse_args(argv)
    over, rover = json.loads(a.adapt), json.loads(a.runtime)
    modes = a.modes.split(",")
    built = A.Adaptation.__init__

    def init(self, library, lo, width, cfg=None, threaded=False):  # every Adaptation the runs build
        built(self, library, lo, width, dataclasses.replace(cfg or A.AdaptConfig(), **over), threaded)

    A.Adaptation.__init__ = init  # type: ignore[method-assign]
    lib = load_library(a.library or default_library_dir())
    sc = load_scenario(a.scenario)

    def config(mode: str, settle_s: float | None = None) -> RuntimeConfig:
        return RuntimeConfig(closed_loop=mode == "closed", adapt=mode == "adapt", settle_s=settle_s,
                             **(rover if mode == "adapt" else {}))

    C._config = config  # type: ignore[assignment]
    for seed in map(int, a.seeds.split(",")):
        t0 = time.time()
        learned, _ = (C.warmed_up(lib, sc, state=a.state, seed=seed) if "adapt" in modes
                      else ({"observations": []}, 0))
        means = {m: [] for m in modes}
        for name, script in C.comparison_scripts(seed=seed)[7:10]:
            settle = a.settle if a.settle is not None else C.whole_cycle_settle_s(lib, script)
            if a.start > 0:  # a stand first: every command as before, the walk begins later
                steps = [{"t": 0.0, "speed": 0.0, "turn_rate": 0.0}] + [
                    {"t": max(s.t, a.start), "speed": s.speed, "turn_rate": s.turn_rate} for s in script.steps]
                script = parse_script({"end": script.end, "commands": steps})
            reps = {m: C.run_mode(lib, script, m, sc, learned, a.state, seed, settle) for m in modes}
            for m in modes:
                segs = [s for s in reps[m]["segments"] if abs(s["commanded_speed"]) + abs(s["commanded_turn_rate"])]
                means[m].append(C.score(reps[m]))
                print(f"seed {seed} {name} {m}: score {C.score(reps[m]):.4f}, switches {reps[m]['switches']}, "
                      f"falls {reps[m]['falls']}")
                for s in segs:
                    e = abs(s["error_speed"]) / C.SCORE_SCALE[0] + abs(s["error_turn_rate"]) / C.SCORE_SCALE[1]
                    print(f"  cmd {s['commanded_speed']:.3f} m/s {s['commanded_turn_rate']:+.3f} rad/s: error {e:.4f}, "
                          f"got {s['achieved_speed']:.3f} {s['achieved_turn_rate']:+.3f}, {s['switches']} switches, "
                          f"{','.join(s['primitives'])}")
        print(json.dumps({"seed": seed, "scenario": a.scenario, "adapt_config": over, "runtime": rover,
                          **{m: round(sum(v) / len(v), 5) for m, v in means.items()},
                          "seconds": round(time.time() - t0)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
