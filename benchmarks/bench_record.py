"""Logging cost per control tick (MCAP and Rerun) against the 10 ms budget; the same as `dyret bench record`
once that is wired. Run: python benchmarks/bench_record.py [--seconds 10] [--json]"""

import argparse
import sys

from dyretkit.record.bench import add_arguments

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    add_arguments(parser)
    args = parser.parse_args()
    sys.exit(args.func(args))
