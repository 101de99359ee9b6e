"""Adaptation vs open and closed loop over the compare timelines x the shipped scenarios (issue 13).

The same code as `dyret bench adaptation` (dyretkit/lab/bench.py, `compare.scenario_benchmark`):
for each scenario (and the nominal robot) adaptation first walks 30 s (`compare.WARMUP`) on that robot,
then every timeline starts from a copy of what it learned; open and closed loop walk the timelines as
they are. Lockstep loopback runs: every number is exactly reproducible. Prints the tables in docs/runtime.md.

    python benchmarks/bench_adaptation.py [--library PATH] [--scenarios a,b] [--timelines 0,7] [--json] [--reach] [--gp]
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    from dyretkit.errors import UserError
    from dyretkit.lab.bench import _add_adaptation_args

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _add_adaptation_args(ap)
    a = ap.parse_args(argv)
    try:
        return a.func(a)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
