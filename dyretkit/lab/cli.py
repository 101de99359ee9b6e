"""`dyret estimate LOG`: the robot's state estimator over a recorded log, judged against the log's motion
capture (a DyRET ROS 1 bag) or its simulator truth (our run MCAP), with `dyret bench estimate`'s figures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret estimate`."""
    p = subparsers.add_parser(
        "estimate", help="run the state estimator over a log (a DyRET ROS 1 bag or a run MCAP) against its mocap",
        description="Feed a recorded log's joint states and IMU to the robot's state estimator (leg kinematics "
                    "and the IMU, as the runtime runs it; docs/estimation.md) and compare its speed, turn rate, "
                    "height and position with the log's motion capture (a DyRET bag's /dyret/sensor/pose) or "
                    "simulator truth (our /ground_truth/odom): one error per gait cycle, median and p90.")
    p.add_argument("log", type=Path, metavar="LOG", help="a ROS 1 .bag, a run.mcap, or a directory holding run.mcap")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--png", type=Path, metavar="OUT", help="draw estimate against reference per gait cycle")
    p.add_argument("--gait-period", type=float, default=None, metavar="S",
                   help="the window of a speed or turn-rate figure (default: the log reader's, 1 s)")
    p.set_defaults(func=estimate_command)


def estimate_command(args: argparse.Namespace) -> int:
    """Read, estimate, compare, print; a bad log is one line and exit 2."""
    from dyretkit.errors import UserError
    from dyretkit.fsutil import PNG_MAGIC, check_output
    from dyretkit.lab.offline import draw, figures, format_text, run_estimator, to_json
    from dyretkit.record.sensorlog import GAIT_PERIOD_S, read_sensor_log

    path = Path(args.log)
    if path.is_dir() and not (path / "run.mcap").is_file():
        from dyretkit.record.recorder import newest_run_dir

        newest = newest_run_dir(path)  # a log root (`--log ROOT`): its newest run
        path = newest if newest is not None else path
    if path.is_dir():
        path = path / "run.mcap"
    if args.gait_period is not None and not (0 < args.gait_period < 60):
        raise UserError(f"--gait-period {args.gait_period}: expected a number of seconds in (0, 60)")
    if args.png is not None:  # `--png LOG` replaced the log with its own figure
        check_output(args.png, "PNG figure", PNG_MAGIC, (path,))
    log = read_sensor_log(path, args.gait_period or GAIT_PERIOD_S)
    result = run_estimator(log, args.gait_period)
    fig = figures(result)
    if args.png is not None:
        draw(result, args.png)
    print(to_json(fig) if args.json else format_text(fig), file=sys.stdout)
    return 0
