"""`dyret bench can` (or `python benchmarks/bench_can.py`): what CAN costs the host per control tick, and
the bus load at the default rate. Each figure is printed beside its baseline: raw python-can moving the
same frames without cantools, MuJoCo alone for the lockstep run, and the 10 ms tick budget."""

from __future__ import annotations

import argparse
import json
import time
import uuid
from collections.abc import Callable
from typing import Any


def _per_call(fn: Callable[[], object], n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def measure(ticks: int = 500) -> dict[str, float]:
    """Each figure as the mean of `ticks` calls, beside the baseline that says what it costs on top."""
    import can

    from dyretkit.bus.base import JointCommand
    from dyretkit.bus.registry import can_bus
    from dyretkit.can.busload import load_table, max_rate, total_load
    from dyretkit.can.codec import Codec
    from dyretkit.robot import load_meta
    from dyretkit.robot.physics import SimRobot

    meta = load_meta()
    codec = Codec()
    x = meta.rest_pose + 0.01
    out: dict[str, float] = {}
    out["encode_setpoints_us"] = 1e6 * _per_call(lambda: codec.setpoint_frames(x, 1), ticks)
    telem = []
    for kind in ("position", "velocity", "effort"):
        telem += codec.telemetry_frames(kind, codec.to_hw(x), 3)
    out["decode_telemetry_us"] = 1e6 * _per_call(lambda: [codec.classify(m) for m in telem], ticks)
    # baseline: cantools' own encode and decode of the same frames (what the codec did before layout.py)
    sp_msgs = [(codec.message(f"SETPOINT_{g}"), codec.decode(f)) for g, f in enumerate(codec.setpoint_frames(x, 1))]
    sp_values = [(m, d.values) for m, d in sp_msgs if d is not None]
    out["encode_setpoints_cantools_us"] = 1e6 * _per_call(
        lambda: [m.encode(v, scaling=True, strict=True) for m, v in sp_values], ticks)
    tm_msgs = [(codec.db.get_message_by_frame_id(f.arbitration_id), bytes(f.data)) for f in telem]
    out["decode_telemetry_cantools_us"] = 1e6 * _per_call(
        lambda: [m.decode(d, decode_choices=False, scaling=True) for m, d in tm_msgs], ticks)

    # baseline: python-can alone moving 3 frames out and 9 back on the virtual bus, no cantools
    ch = f"bench-{uuid.uuid4().hex}"
    a, b = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    sp = codec.setpoint_frames(x, 1)

    def raw_tick() -> None:
        for m in sp:
            a.send(m)
        for _ in sp:
            b.recv(0.0)
        for m in telem:
            b.send(m)
        for _ in telem:
            a.recv(0.0)
    out["raw_python_can_tick_us"] = 1e6 * _per_call(raw_tick, ticks)
    a.shutdown()
    b.shutdown()

    # the whole lockstep tick over CAN (encode, send, emulator decode + physics + telemetry, receive)
    robot = SimRobot()

    def physics_tick() -> None:
        robot.set_targets(x)
        robot.step(0.01)

    out["physics_only_tick_us"] = 1e6 * _per_call(physics_tick, ticks)
    with can_bus(interface="virtual", channel=f"bench-{uuid.uuid4().hex}", emulate=True) as bus:
        bus.arm()
        k = [0]

        def can_tick() -> None:
            k[0] += 1
            bus.cycle(JointCommand(t_ns=k[0] * 10_000_000, position=x))  # what a runtime tick does
        out["can_lockstep_tick_us"] = 1e6 * _per_call(can_tick, ticks)
    out["can_overhead_tick_us"] = out["can_lockstep_tick_us"] - out["physics_only_tick_us"]
    db = codec.db
    out["bus_load_100hz_classic_pct"] = 100 * total_load(load_table(db, 100.0))
    out["bus_load_100hz_fd_pct"] = 100 * total_load(load_table(db, 100.0, fd=True))
    out["max_rate_classic_hz"] = max_rate(db)
    out["max_rate_fd_hz"] = max_rate(db, fd=True)
    return out


def report(r: dict[str, float]) -> str:
    """The figures as a table a reader can hold against the 10 ms tick budget."""
    return "\n".join([
        "CAN cost per 100 Hz control tick (budget 10000 us), python-can virtual bus, this machine:",
        f"  encode 3 setpoint frames (codec)           {r['encode_setpoints_us']:8.1f} us",
        f"  baseline: cantools' encode alone           {r['encode_setpoints_cantools_us']:8.1f} us",
        f"  decode + check 9 telemetry frames (codec)  {r['decode_telemetry_us']:8.1f} us",
        f"  baseline: cantools' decode alone           {r['decode_telemetry_cantools_us']:8.1f} us",
        f"  baseline: raw python-can, same 12 frames   {r['raw_python_can_tick_us']:8.1f} us",
        f"  lockstep tick over CAN with MuJoCo         {r['can_lockstep_tick_us']:8.1f} us",
        f"  baseline: MuJoCo alone (set_targets+step)  {r['physics_only_tick_us']:8.1f} us",
        f"  => CAN overhead per tick                   {r['can_overhead_tick_us']:8.1f} us",
        "Bus load at 100 Hz (worst-case stuffing; budget 70 %):",
        f"  classic CAN 1 Mbit/s   {r['bus_load_100hz_classic_pct']:5.1f} %  (max rate {r['max_rate_classic_hz']:.0f} Hz)",
        f"  CAN-FD 1/5 Mbit/s      {r['bus_load_100hz_fd_pct']:5.1f} %  (max rate {r['max_rate_fd_hz']:.0f} Hz)",
    ])


def _run(args: argparse.Namespace) -> int:
    r = measure(args.ticks)
    print(json.dumps(r, indent=1) if args.json else report(r))
    return 0


def register_bench(bench_subparsers: Any) -> None:
    """`dyret bench can`: registered by `dyretkit.bench` with the other benchmarks."""
    p = bench_subparsers.add_parser("can", help="CAN encode/send/receive cost per tick and bus load")
    p.add_argument("--ticks", type=int, default=500, help="calls per measured figure (default 500)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=_run)


def main(argv: list[str] | None = None) -> int:
    """`python benchmarks/bench_can.py`, the same benchmark without the dyret CLI."""
    parser = argparse.ArgumentParser(prog="bench_can", description=__doc__)
    sub = parser.add_subparsers(dest="bench")
    register_bench(sub)
    args = parser.parse_args(["can", *(argv or [])])
    return args.func(args)
