"""`dyret can ...`: protocol tools and `dyret can emulator`, the firmware emulator on its own (`dyret emulator`,
the older spelling, still works and is not listed)."""

from __future__ import annotations

import argparse
import struct
import threading
import time
import zlib
from collections import Counter
from pathlib import Path

from dyretkit.can import protocol as P
from dyretkit.cliargs import (
    add_bus_arguments,
    duration_s,
    open_can_bus,
    positive_float,
    positive_int,
    rate_hz,
)
from dyretkit.errors import UserError
from dyretkit.userdata import printable, regular_file

OLD_SPELLINGS = {"emulator": "can emulator"}  # registered too, without help: `dyret --help` does not list them
_EMULATOR_DESCRIPTION = ("The robot's firmware as the CAN protocol specifies it (docs/can-protocol.md), on a "
                         "python-can bus in real time: announces itself, answers arming, applies setpoints "
                         "through its watchdog and sends telemetry; with --physics the servos are MuJoCo's and the "
                         "IMU frames relay the simulated Xsens.")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret can` and its sub-commands (load, generate, inspect, emulator)."""
    can_p = subparsers.add_parser("can", help="CAN protocol tools: bus load, generated files, log inspection, "
                                              "the firmware emulator")
    sub = can_p.add_subparsers(dest="can_command", metavar="SUBCOMMAND")
    can_p.set_defaults(func=lambda _args: can_p.print_help() or 2)

    load = sub.add_parser("load", help="bus-load table from the DBC (worst-case bit stuffing)")
    load.add_argument("--rate", type=positive_float, default=P.DEFAULT_CONTROL_HZ, help="control rate, Hz")
    load.add_argument("--bitrate", type=positive_int, default=1_000_000, help="nominal bit rate, bit/s")
    load.add_argument("--fd", action="store_true", help="CAN-FD: one setpoint frame for all 12 joints")
    load.add_argument("--data-bitrate", type=positive_int, default=None, help="FD data-phase bit rate, bit/s")
    load.add_argument("--limit", type=float, default=0.7, help="budget as a fraction (default 0.7)")
    load.set_defaults(func=cmd_load)

    gen = sub.add_parser("generate", help="rewrite the DBC, the C codec and the doc's bus-load table")
    gen.add_argument("--check", action="store_true", help="only report stale files (exit 1 if any)")
    gen.set_defaults(func=cmd_generate)

    insp = sub.add_parser("inspect", help="decode a CAN log (.asc/.blf/.log) with the DBC and count frames")
    insp.add_argument("log", type=Path, metavar="LOG", help="a python-can log file (.asc, .blf or .log)")
    insp.set_defaults(func=cmd_inspect)

    _emulator_arguments(sub.add_parser("emulator", help="run the firmware emulator on a CAN bus (real time)",
                                       description=_EMULATOR_DESCRIPTION))
    # the older spelling: no help, so `dyret --help` does not list it (old scripts and docs keep working)
    _emulator_arguments(subparsers.add_parser("emulator", description=_EMULATOR_DESCRIPTION + " The same as "
                                              "`dyret can emulator`, its newer spelling."))


def _emulator_arguments(emu: argparse.ArgumentParser) -> None:
    emu.add_argument("--rate", type=rate_hz, default=P.DEFAULT_CONTROL_HZ,
                     help=f"control rate, Hz (default {P.DEFAULT_CONTROL_HZ:g})")
    emu.add_argument("--physics", action="store_true", help="back the servos with the MuJoCo robot")
    emu.add_argument("--duration", type=duration_s, default=None, help="seconds (default: until Ctrl-C)")
    add_bus_arguments(emu)
    emu.set_defaults(func=cmd_emulator)


def cmd_load(args: argparse.Namespace) -> int:
    """The bus-load table, and exit 2 if the schedule does not fit the budget (CI reads the status)."""
    from dyretkit.can.busload import check_budget, markdown_table
    from dyretkit.can.dbc import load_database

    db = load_database()
    print(markdown_table(db, args.rate, args.bitrate, args.fd, args.data_bitrate, args.limit))
    check_budget(db, args.rate, args.bitrate, args.fd, args.data_bitrate, args.limit)
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    """`dyret can generate [--check]`: rewrite the files derived from the protocol, or with --check list the
    stale ones and exit 1 if there are any."""
    from dyretkit.can.generate import stale, write_all

    if args.check:
        old = stale()
        for p in old:
            print(f"stale: {p}")
        if not old:
            print("all generated CAN files are current")
        return 1 if old else 0
    for p in write_all():
        print(f"wrote {p}")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    """A log decoded with the committed DBC: what a capture from the real bus says, frame by frame."""
    import can
    from can.io.blf import BLFParseError  # an Exception of its own, not a ValueError

    from dyretkit.can.codec import Codec

    regular_file(args.log, "CAN log")
    if args.log.suffix.lower() not in (".asc", ".blf", ".log"):
        raise UserError(f"{args.log}: expected a .asc, .blf or .log CAN log")
    codec = Codec()
    names: Counter[str] = Counter()
    try:
        for msg in can.LogReader(str(args.log)):
            d, reason = codec.classify(msg)
            names[d.name if d is not None else f"<{reason}>"] += 1
    except (ValueError, OSError, EOFError, struct.error, zlib.error, BLFParseError) as exc:  # truncated, flipped
        raise UserError(f"{args.log}: cannot read CAN log, corrupt or truncated "
                        f"({exc.__class__.__name__}: {printable(str(exc), 120)})") from None
    if not names:  # the text readers skip every line they do not parse: a file that is no log reads as empty
        raise UserError(f"{args.log}: no CAN frame in it (an empty capture, or not a CAN log)")
    for name, n in sorted(names.items()):
        print(f"{name:24s} {n}")
    print(f"{'total':24s} {sum(names.values())}")
    return 0


def cmd_emulator(args: argparse.Namespace) -> int:
    """The emulator on the bus the flags name until --duration or Ctrl-C, then its state and counters."""
    from tqdm import tqdm

    from dyretkit.can.emulator import FirmwareEmulator

    robot = imu = None
    if args.physics:  # the MuJoCo robot, and the IMU it carries relayed in the IMU frames (seed 0)
        from dyretkit.robot.imu_noise import XSENS_MTI30, SimulatedImu
        from dyretkit.robot.physics import SimRobot

        robot = SimRobot()
        imu = SimulatedImu(XSENS_MTI30, seed=0)
    bus = open_can_bus(args)
    emu = FirmwareEmulator(bus, robot, control_period_s=1.0 / args.rate, fd=bool(getattr(args, "fd", False)),
                           imu=imu)
    stop = threading.Event()
    try:
        emu.announce()
        worker = threading.Thread(target=emu.run, args=(stop, args.duration), daemon=True)
        worker.start()
        with tqdm(total=args.duration, unit="s", desc="emulator", disable=args.duration is None) as bar:
            start = time.monotonic()
            while worker.is_alive():
                worker.join(0.5)
                bar.n = round(min(time.monotonic() - start, args.duration or 0.0), 1)
                bar.set_postfix_str(emu.state.name)
                bar.refresh()
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        bus.shutdown()
    print(f"state {emu.state.name}; " + ", ".join(f"{k} {v}" for k, v in sorted(emu.counters.items())))
    return 0
