"""Whether a change to the tick changed what it sends: six lockstep walks, every setpoint and the report.

A cost pass must leave the setpoints bit-identical. Run this in two checkouts (each with its own venv) and
compare the two digests: per walk, a hash of every setpoint sent (time, sequence number and the 12 values'
bytes, tick by tick) and of the report without its timing (`loop`, the segments' `overruns`, the library's
path: what the machine's load or the checkout's place gives, not the runtime). The walks: the defaults, with
adaptation, with the closed loop, with tight rate and joint limits (the safety layer clamping every tick), on
another seed and leg, and the benchmark's walk with an e-stop and a re-arm (`dyret bench runtime`).

    python benchmarks/same_setpoints.py --out new.json        # in each checkout
    python benchmarks/same_setpoints.py --compare old.json new.json

About 10 s per checkout on one core. Exits 1 when the two differ, naming the first tick that does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.fsutil import atomic_write_text
from dyretkit.lab.bench import _library
from dyretkit.runtime import Runtime, RuntimeConfig
from dyretkit.runtime.runtime import play
from dyretkit.runtime.script import parse_script

SCRIPT = {"end": 30.0, "commands": [
    {"t": 0, "speed": 0.05, "turn_rate": 0.0}, {"t": 4, "speed": 0.05, "turn_rate": 0.3},
    {"t": 7, "speed": 0.1, "turn_rate": -0.3}, {"t": 10, "speed": 0.0, "turn_rate": 0.0},
    {"t": 12.5, "speed": 0.5, "turn_rate": 0.9}, {"t": 16, "speed": 0.08, "turn_rate": 0.5},
    {"t": 18, "speed": 0.02, "turn_rate": -0.6}, {"t": 21, "speed": 0.06, "turn_rate": 0.1},
    {"t": 21.7, "speed": 0.07, "turn_rate": 0.05}, {"t": 22.3, "speed": -0.02, "turn_rate": 0.0},
    {"t": 25, "speed": 0.04, "turn_rate": 0.2}]}

WALKS = {"default": (RuntimeConfig(), {}), "adapt": (RuntimeConfig(adapt=True), {}),
         "closed_loop": (RuntimeConfig(closed_loop=True), {}),
         "clamping": (RuntimeConfig(tip_guard=False, rate_margin=0.3, limit_margin_rad=0.35), {}),
         "seed3_femur20": (RuntimeConfig(), {"seed": 3, "femur_mm": 20.0})}


class _Tape(LoopbackBus):
    """The loopback bus, keeping a hash of each setpoint it is sent."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.sent: list[str] = []

    def cycle(self, command):
        if command is not None:
            raw = np.asarray(command.position, dtype=np.float64).tobytes()
            self.sent.append(hashlib.sha256(f"{command.t_ns}/{command.seq}/".encode() + raw).hexdigest()[:16])
        return super().cycle(command)


def _report_hash(report: dict) -> str:
    doc = json.loads(json.dumps(report, default=str))
    doc.pop("loop", None)
    doc["library"].pop("path", None)
    for seg in doc.get("segments", []):
        seg.pop("overruns", None)
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def digest() -> dict:
    lib = _library(None)
    out = {}
    for name, (cfg, kw) in WALKS.items():
        bus = _Tape(control_period_s=cfg.period_s, **kw)
        report = play(lib, bus, parse_script(SCRIPT), cfg)
        out[name] = {"setpoints": bus.sent, "report": _report_hash(report)}
    bus = _Tape(control_period_s=0.01)
    rt = Runtime(lib, bus, RuntimeConfig())
    with rt:
        cmds = [(0.05, 0.0), (0.05, 0.3), (0.1, -0.3)]
        for i in range(600):
            rt.command(*cmds[i // 200])
            rt.step()
        rt.estop()
        rt.step()
        rt.rearm()
        for _ in range(300):
            rt.command(0.05, 0.2)
            rt.step()
        out["bench_estop"] = {"setpoints": bus.sent, "report": _report_hash(rt.report())}
    return out


def compare(a: dict, b: dict) -> bool:
    same = True
    for name in a:
        sa, sb = a[name]["setpoints"], b.get(name, {}).get("setpoints", [])
        first = next((i for i, (x, y) in enumerate(zip(sa, sb, strict=False)) if x != y), None)
        if first is None and len(sa) != len(sb):
            first = min(len(sa), len(sb))
        report = a[name]["report"] == b.get(name, {}).get("report")
        print(f"{name}: {len(sa)} setpoints " + ("identical" if first is None else f"DIFFER from tick {first}")
              + ", report " + ("identical" if report else "DIFFERS"))
        same = same and first is None and report
    return same


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="write this checkout's digest here (JSON)")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two digests")
    args = ap.parse_args(argv)
    if args.compare:
        a, b = (json.loads(Path(p).read_text(encoding="utf-8")) for p in args.compare)
        return 0 if compare(a, b) else 1
    if not args.out:
        ap.error("give --out FILE or --compare A B")
    atomic_write_text(args.out, json.dumps(digest()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
