"""`dyret replay LOG [--rrd OUT | --spawn | --connect ADDRESS] [--topic-map TOPIC=ROLE ...] [--gait-period S]`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dyretkit.errors import UserError
from dyretkit.fsutil import RERUN_MAGIC, check_output


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret replay`."""
    p = subparsers.add_parser(
        "replay", help="turn a run log (ours, any ROS 2 MCAP or a DyRET ROS 1 bag) or an evolve log into a Rerun "
                       "recording",
        description="Read LOG front to back (a log whose writer was killed is read up to its last flushed "
                    "chunk) and write a Rerun recording. A run log gives the robot in 3D (posed from the "
                    "measured joints when the log has no body pose), setpoint vs measured per joint, "
                    "commanded vs achieved speed and turn rate, the active primitive, events and loop timing; "
                    "an evolve log gives the archive heatmap per generation and the metric curves. In a ROS 2 "
                    "log that dyretkit did not write, topics are drawn by message type (JointState with this "
                    "robot's joint names, TFMessage, Twist/TwistStamped, Odometry, Imu); --topic-map decides "
                    "the rest. A ROS 1 bag (.bag) is read the same way, with DyRET's own messages "
                    "(dyret_common State and Pose) and its frames mapped to ours (docs/replay-ros1.md); a bag "
                    "that is truncated, unindexed or has stamps going backwards is refused in one line. The "
                    "summary says what was drawn and what was skipped, per topic.")
    p.add_argument("log", type=Path, metavar="LOG",
                   help="run.mcap, evolve.mcap, any ROS 2 .mcap, a ROS 1 .bag, a directory holding run.mcap or "
                        "evolve.mcap, or a log root (--log ROOT): its newest run")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--rrd", type=Path, metavar="OUT", help="write this .rrd (default: LOG.replay.rrd beside the log)")
    out.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream to it")
    out.add_argument("--connect", metavar="ADDRESS", help="stream to a running viewer (host:port or rerun+http URL)")
    p.add_argument("--topic-map", action="append", metavar="TOPIC=ROLE", default=None,
                   help="draw TOPIC as ROLE (repeatable): joint_states, joint_setpoints, command, achieved, "
                        "body_pose, odometry, imu, primitive_switch, events, loop_timing, adaptation, dyret_state, "
                        "dyret_command, mocap, ground_truth, or skip")
    p.add_argument("--femur-mm", type=float, default=None,
                   help="leg extension for the 3D model when the log carries none (default: from the log)")
    p.add_argument("--tibia-mm", type=float, default=None, help="as --femur-mm")
    p.add_argument("--gait-period", type=float, default=None, metavar="S",
                   help="window of the speed and turn rate a motion-capture topic implies (default 1.0 s, the "
                        "paper's gait period)")
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from dyretkit.record.replay import parse_topic_map, replay, replay_evolve_dir

    topic_map = parse_topic_map(args.topic_map)
    evolve_dir = False
    if args.log.is_dir() and not (args.log / "run.mcap").is_file() and not (args.log / "evolve.mcap").is_file():
        from dyretkit.record.recorder import newest_run_dir

        newest = newest_run_dir(args.log)  # a log root (`--log ROOT`): its newest run
        if newest is not None:
            print(f"dyret replay: the newest run under {args.log}: {newest.name}", file=sys.stderr)
            args.log = newest
    if args.log.is_dir():  # a run directory: its run.mcap, or an evolve run's segments
        if (args.log / "run.mcap").is_file():
            args.log = args.log / "run.mcap"
        elif (args.log / "evolve.mcap").is_file():
            evolve_dir = True
        else:
            raise UserError(f"{args.log}: a directory without run.mcap, evolve.mcap or runs (run-*/run.mcap); "
                            "give the log file")
    rrd = args.rrd
    if rrd is None and not args.spawn and not args.connect:
        rrd = args.log / "evolve.replay.rrd" if evolve_dir else args.log.with_suffix(".replay.rrd")
    if rrd is not None:  # not the log being read, not a file that is not a recording
        sources = tuple(args.log.glob("evolve*.mcap")) if evolve_dir else (args.log,)
        check_output(rrd, "Rerun recording", RERUN_MAGIC, sources)
    if evolve_dir:
        if topic_map:
            raise UserError("--topic-map is for run logs; an evolve log has its own two topics")
        result = replay_evolve_dir(args.log, rrd=rrd, spawn=args.spawn, connect=args.connect)
    else:
        from dyretkit.record.sensorlog import GAIT_PERIOD_S

        result = replay(args.log, rrd=rrd, spawn=args.spawn, connect=args.connect, femur_mm=args.femur_mm,
                        tibia_mm=args.tibia_mm, topic_map=topic_map,
                        gait_period_s=GAIT_PERIOD_S if args.gait_period is None else args.gait_period)
    n = sum(result.counts.values())
    where = str(rrd) if rrd is not None else "the viewer"
    tail = " (log ends without a footer: read up to its last flushed chunk)" if result.truncated else ""
    what = "evolve log" if result.kind == "evolve" else f"model: {result.model_source}"
    sys.stdout.write(f"replayed {n} messages from {args.log} to {where}; {what}{tail}\n")
    for line in result.summary():
        sys.stdout.write(f"  {line}\n")
    return 0
