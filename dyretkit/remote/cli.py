"""`dyret serve`: run the robot until stopped, commanded over Foxglove WebSocket and zenoh."""

from __future__ import annotations

import argparse

from dyretkit.remote.messages import MAX_SPEED, MAX_TURN_RATE

DEADMAN_S = 0.5  # five missed messages of the shipped layout's 10 Hz Teleop panel (docs/remote.md)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret serve`, which takes the same runtime options as `dyret run`."""
    from dyretkit.runtime.cli import add_runtime_options

    p = subparsers.add_parser(
        "serve", help="run the robot until stopped, commanded over Foxglove WebSocket and zenoh",
        description="The runtime in real time (loopback or CAN) until Ctrl-C or SIGTERM (ramp to rest, "
                    "disarm, log closed, exit 0; 1 after an e-stop, a fault or a stopped log). Other processes send geometry_msgs/msg/Twist on /cmd_vel "
                    "and watch the robot live (docs/remote.md).")
    add_runtime_options(p, script=False)
    r = p.add_argument_group("remote")
    r.add_argument("--listen", metavar="ADDR", default="127.0.0.1",
                   help="address the Foxglove server binds (default 127.0.0.1; 0.0.0.0 for other machines)")
    r.add_argument("--foxglove-port", type=int, default=8765, metavar="PORT",
                   help="Foxglove WebSocket port (default 8765; 0: any free port; -1: no Foxglove server)")
    r.add_argument("--token-file", metavar="FILE",
                   help="'operator TOKEN' / 'viewer TOKEN' lines (mode 600): Foxglove clients must present "
                        "one (Authorization: Bearer, or ?token=); required with --listen beyond loopback")
    r.add_argument("--zenoh-config", metavar="FILE",
                   help="a zenoh JSON5 config with TLS, user-password or access control; required for a "
                        "--zenoh-listen beyond loopback (docs/remote.md)")
    r.add_argument("--no-zenoh", dest="zenoh", action="store_false", help="no zenoh session")
    r.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                   help="zenoh endpoint to connect to, repeatable (default tcp/127.0.0.1:7447, where "
                        "zenoh-bridge-ros2dds listens, unless --zenoh-listen is given)")
    r.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, repeatable (e.g. tcp/127.0.0.1:7448)")
    r.add_argument("--namespace", default="", help="ROS 2 namespace of the zenoh keys (robot1 -> robot1/cmd_vel)")
    r.add_argument("--deadman", type=float, default=DEADMAN_S, metavar="S",
                   help=f"no valid command for this long -> ramp to rest (default {DEADMAN_S})")
    r.add_argument("--max-speed", type=float, default=MAX_SPEED, metavar="M_S",
                   help=f"reject commands faster than this (default {MAX_SPEED} m/s)")
    r.add_argument("--max-turn-rate", type=float, default=MAX_TURN_RATE, metavar="RAD_S",
                   help=f"reject commands turning faster than this (default {MAX_TURN_RATE} rad/s)")
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    from dyretkit.remote.serve import serve_command

    return serve_command(args)
