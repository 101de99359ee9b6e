"""Which gaits topple a robot in a walk longer than the one their labels came from?

docs/decisions/0024-the-payload-topples-are-in-the-labels-not-the-tilt.md rests on these numbers. The
payload robot's falls under the closed loop (3.0.0, `dyret bench adaptation`, seeds 22 and 24) are both
on one gait, p0066, whose labels say it never falls: the library walked it 10 s from rest under each
scenario. Walked 40 s from rest on the payload robot it falls after 35 s, on every IMU seed tried; after a
switch, inside a run, it fell 4.5 and 6.5 s after it took over. Here every gait of a library is walked
`SECONDS` from rest on each scenario's robot (the library's own evaluation, only longer), and the table
row says which fell, against the gaits the library's table already marks (3.0.0's spread fall rate over
its scenarios; 4.0.0's `conditions`, the condition of the scenario's name):

    python benchmarks/study_long_walks.py [--scenarios nominal,payload] [--library PATH]

About 20 s per scenario for 3.0.0's 56 gaits and 3 minutes for 4.0.0's 338 on one core. The experiment
of the decision runs a `dyret` command as if the library's table had marked such gaits
(`avoided_from_start`: the tip guard then avoids them from the start, as it avoids the table's marginal
gaits), e.g.:

    python benchmarks/study_long_walks.py avoid p0002,p0023,p0066,p0057 bench adaptation --scenarios payload --modes closed,adapt --timelines 7,8,9 --seed 22 --state estimate
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

SECONDS = 40.0  # four times the label walk: long enough for p0066's fall on the payload robot (35 s)


def long_walk_fallers(lib, scenario, seconds: float = SECONDS, ids: Sequence[str] | None = None) -> list[str]:
    """The gaits (of `ids`, default every one) that fall when walked `seconds` from rest on `scenario`'s
    robot, with the library's own evaluation settings otherwise (start noise, fall rule, model)."""
    import numpy as np

    from dyretkit.evaluate.evaluator import evaluate_params

    chosen = [p for p in lib.primitives if ids is None or p.id in ids]
    cfg = dataclasses.replace(lib.evaluation_config(), duration_s=seconds)
    params = np.stack([p.params for p in chosen])
    v = None if scenario.is_nominal else [scenario.variation] * len(chosen)
    res = evaluate_params(params, cfg, v)
    return [p.id for p, fell in zip(chosen, res.fallen, strict=True) if fell]


def table_fallers(lib, scenario) -> list[str]:
    """The gaits the library's own labels mark as falling: under the condition named as the scenario
    (4.0.0's table), or under any of its robust-evaluation scenarios (3.0.0's spread)."""
    names = lib.condition_names()
    if names is not None:
        if scenario.name not in names:
            return []
        return [p.id for p in lib.primitives if p.conditions and p.conditions[scenario.name].fall_rate > 0]
    return [p.id for p in lib.primitives if p.spread is not None and p.spread.fall_rate > 0]


@contextmanager
def avoided_from_start(ids: Sequence[str]) -> Iterator[None]:
    """Every runtime built inside this block avoids the gaits `ids` from its start: the tip guard's mask
    of the table's marginal gaits (tip_guard.table_marginal) with these added. What the runtime would do
    if the library's table marked them as falling, and nothing else changes."""
    import numpy as np

    from dyretkit.runtime import tip_guard

    table_marginal = tip_guard.table_marginal
    extra = set(ids)

    def marginal(library, fall_rate):
        return table_marginal(library, fall_rate) | np.array([p.id in extra for p in library.primitives])

    tip_guard.table_marginal = marginal
    try:
        yield
    finally:
        tip_guard.table_marginal = table_marginal


COLUMNS = ["scenario", f"fall in {SECONDS:g} s from rest", "marked by the table", "not marked"]


def row(lib, sc) -> list[str]:
    long = long_walk_fallers(lib, sc)
    table = set(table_fallers(lib, sc))
    missed = [pid for pid in long if pid not in table]
    return [sc.name, ", ".join(long) or "none", str(sum(pid in table for pid in long)), ", ".join(missed) or "none"]


def main(argv: list[str] | None = None) -> int:
    import sys

    from dyretkit.lab.compare import scenario_study

    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["avoid"]:
        from dyretkit.cli import main as dyret

        ids = [pid for pid in (args[1] if len(args) > 1 else "").split(",") if pid]
        if not ids or len(args) < 3:
            print("error: avoid: expected IDS (comma-separated gait ids) and a dyret command", file=sys.stderr)
            return 2
        with avoided_from_start(ids):
            return dyret(args[2:])
    return scenario_study(argv, __doc__, "nominal,low-friction,weak-servos,weak-knee,blocked-servo,short-leg,payload",
                          COLUMNS, row)


if __name__ == "__main__":
    raise SystemExit(main())
