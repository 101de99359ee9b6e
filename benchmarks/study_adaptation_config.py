"""Adaptation's benchmark score under another AdaptConfig, per robot, state and seed.

docs/estimation.md "Downstream" rests on these numbers: the runs of `dyret bench adaptation --timelines
7,8,9 --seed S --state truth|estimate` (the 30 s warm-up, then the three drawn timelines, lockstep), with
adaptation built from `AdaptConfig(**overrides)` instead of the defaults (the closed loop does not read it).
No floor (`reach`) is computed. One JSON line per case and mode.

    python benchmarks/study_adaptation_config.py '{"min_samples": 2}' closed,adapt \\
        nominal:truth:12 nominal:estimate:12 blocked-servo:truth:13 ...

20-110 s per case on this two-core machine.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time


def main(argv: list[str]) -> int:
    import dyretkit.runtime.adaptation as A
    from dyretkit.lab import compare as C
    from dyretkit.lab.scenario import load_scenario
    from dyretkit.library.loader import default_library_dir, load_library

    over = json.loads(argv[0])
    modes = tuple(argv[1].split(","))
    built = A.Adaptation.__init__

    def init(self, library, lo, width, cfg=None, threaded=False):  # every Adaptation the runs build
        built(self, library, lo, width, dataclasses.replace(cfg or A.AdaptConfig(), **over), threaded)

    A.Adaptation.__init__ = init  # type: ignore[method-assign]
    lib = load_library(default_library_dir())
    for case in argv[2:]:
        name, state, seed = case.split(":")
        t0 = time.time()
        sc = load_scenario(name)
        scripts = C.comparison_scripts(seed=int(seed))[7:10]
        learned, warm_falls = (C.warmed_up(lib, sc, state=state, seed=int(seed)) if "adapt" in modes
                               else ({"observations": []}, 0))
        rows = C.compare(lib, scripts, sc, modes, learned, state, int(seed))
        for m in modes:
            runs = [r[m] for r in rows]
            print(json.dumps({"config": over, "case": case, "mode": m, "mean": sum(runs) / len(runs),
                              "runs": [round(v, 4) for v in runs],
                              "switches": [r["switches"][modes.index(m)] for r in rows],
                              "falls": sum(r["falls_by_mode"][m] for r in rows), "warmup_falls": warm_falls,
                              "seconds": round(time.time() - t0)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
