"""`dyret bench record`: what logging costs per 100 Hz control tick, against the tick budget.

The channels of one tick (command, setpoints, measured joints, body pose and twist, achieved speed, loop
timing, optionally one CAN frame) come from a real simulated run recorded beforehand, so physics is not
timed; each configuration replays them through a Recorder as a control loop would, flushes included. The
baseline is the NullRecorder (the cost of the calls alone) and the budget is the 10 ms tick.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from dyretkit.record.null import NullRecorder


class _Tape(NullRecorder):
    """Keeps every call of a run, to be played into another recorder."""

    def __init__(self) -> None:
        self.calls: list[list[tuple[str, tuple, dict]]] = [[]]

    def __getattribute__(self, name: str) -> Any:
        if name in ("command", "switch", "setpoints", "joint_state", "body", "odom", "achieved", "event",
                    "loop_timing", "can_frame"):
            calls = object.__getattribute__(self, "calls")
            return lambda *a, **kw: calls[-1].append((name, a, kw))
        return object.__getattribute__(self, name)


def _tape(ticks: int, can: bool) -> list[list[tuple[str, tuple, dict]]]:
    from dyretkit.record.simrun import SimRun

    tape, sim = _Tape(), SimRun.start()
    for _ in range(ticks):
        sim.step(tape, can=can)
        tape.calls.append([])
    return tape.calls[:-1]


def _play(rec: NullRecorder, ticks: list) -> np.ndarray:
    """As fast as it goes, but with the flush a real 100 Hz loop would do once a second: every 100th tick
    (the recorders here have a flush period longer than the benchmark, so their clock never flushes)."""
    from dyretkit.record.simrun import TICK_S

    per_tick = np.empty((2, len(ticks)))
    per_second = int(round(1.0 / TICK_S))
    for i, calls in enumerate(ticks):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        for name, args, kwargs in calls:
            getattr(rec, name)(*args, **kwargs)
        if i % per_second == per_second - 1:
            rec.flush()
        per_tick[:, i] = time.perf_counter_ns() - t0, time.thread_time_ns() - c0
    return per_tick


def bench_record(seconds: float = 10.0, can: bool = True) -> dict:
    """Logging cost per control tick of a scripted run (`SimRun`) with no recorder, MCAP, and MCAP with Rerun,
    against the tick's budget: the figure that says logging fits in the loop."""
    from dyretkit.record.recorder import Recorder
    from dyretkit.record.simrun import TICK_S, SimRun

    ticks = _tape(int(round(seconds / TICK_S)), can)
    budget_us = TICK_S * 1e6
    configs_out: dict[str, dict[str, float | int | dict[str, int]]] = {}
    out = {"ticks": len(ticks), "budget_us": budget_us, "messages_per_tick": len(ticks[1]), "configs": configs_out,
           "load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        configs = {
            "null (baseline)": lambda d: NullRecorder(),
            "mcap": lambda d: Recorder(d, metadata={"bench": "mcap"}, flush_period_s=1e6),
            "mcap + rrd": lambda d: Recorder(d, metadata={"bench": "rrd"}, rrd=d / "run.rrd",
                                             model=SimRun.start().robot.model, flush_period_s=1e6),
        }
        for k, (name, make) in enumerate(configs.items()):
            d = Path(tmp) / f"config{k}"
            rec = make(d)
            wall = time.perf_counter()
            try:
                per, cpu = _play(rec, ticks)
            finally:
                t0 = time.perf_counter_ns()
                rec.close()
                close_us = (time.perf_counter_ns() - t0) / 1e3
            wall = time.perf_counter() - wall
            sizes = {p.name: p.stat().st_size for p in d.glob("run.*")} if d.exists() else {}
            first, per, cpu = per[0], per[1:], cpu[1:]  # the first tick compiles each message type's encoder
            configs_out[name] = {
                "first_tick_us": float(first / 1e3), "mean_us": float(per.mean() / 1e3),
                "cpu_mean_us": float(cpu.mean() / 1e3), "cpu_max_us": float(cpu.max() / 1e3), "median_us": float(np.median(per) / 1e3),
                "p99_us": float(np.percentile(per, 99) / 1e3), "max_us": float(per.max() / 1e3),
                "share_of_budget": float(per.mean() / 1e3 / budget_us), "close_us": close_us,
                "wall_s": wall, "bytes": sizes,
            }
    return out


def cmd_bench_record(args: argparse.Namespace) -> int:
    """`dyret bench record`: print (or `--json`) the logging cost."""
    r = bench_record(seconds=args.seconds, can=not args.no_can)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"logging cost per control tick: {r['ticks']} ticks of a recorded simulated run, "
          f"{r['messages_per_tick']} recorder calls per tick, budget {r['budget_us']:.0f} µs (100 Hz)")
    print(f"machine: {r['cpus']} cores, 1-min load average {r['load_average_1min']:.2f} before the run "
          "(tails grow with the load: other work preempts the loop)")
    print(f"{'recorder':16s} {'mean µs':>9s} {'median µs':>9s} {'p99 µs':>8s} {'max µs':>8s} {'budget':>7s} "
          f"{'cpu mean µs':>11s} {'cpu max µs':>10s} {'1st tick µs':>11s} {'close ms':>9s}  files")
    for name, c in r["configs"].items():
        files = ", ".join(f"{k} {v / 1024:.0f} KiB" for k, v in c["bytes"].items())
        print(f"{name:16s} {c['mean_us']:9.1f} {c['median_us']:9.1f} {c['p99_us']:8.1f} {c['max_us']:8.0f} "
              f"{c['share_of_budget']:7.2%} {c['cpu_mean_us']:11.1f} {c['cpu_max_us']:10.0f} "
              f"{c['first_tick_us']:11.0f} {c['close_us'] / 1e3:9.1f}  {files}")
    print("mean/median/p99/max over the ticks after the first; max is a tick that closed an MCAP chunk and sent a "
          "Rerun batch (every 100th); budget = mean / tick period; "
          "cpu = this thread's CPU time (what the tick costs without preemption by other processes).")
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `dyret bench record`, shared with the module's own entry point."""
    from dyretkit.cliargs import duration_s

    p.add_argument("--seconds", type=duration_s, default=10.0, help="simulated seconds of run to log (default 10)")
    p.add_argument("--no-can", action="store_true", help="leave out the raw CAN frame channel")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_bench_record)


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret bench record`."""
    add_arguments(bench_subparsers.add_parser("record", help="logging cost per control tick (MCAP and Rerun)"))
