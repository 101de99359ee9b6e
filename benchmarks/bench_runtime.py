"""Runtime compute per tick against the tick budget (100 Hz, 500 Hz, 1 kHz): `python benchmarks/bench_runtime.py`.
The same as `dyret bench runtime` (dyretkit/lab/bench.py)."""

import sys

from dyretkit.lab.bench import main

if __name__ == "__main__":
    sys.exit(main())
