"""Real-time soak of the runtime with logging: `python benchmarks/soak_runtime.py [--minutes 10]`.

The loopback robot at wall-clock speed walks the demo timeline (sim/scripts/demo.yaml) over and over for
`--minutes`, recording everything to run.mcap as `dyret run --log` does. Reported: control ticks expected
(minutes x rate), run, skipped (a late tick skips the deadlines it missed, docs/runtime.md) and logged
(/joint_setpoints messages in the finished log, from its summary); start jitter p50/p99/max; compute
p50/p99/max; overruns; falls; the final state and whether logging held. A benchmark, not a test: what
it measures depends on the machine's load (run it on a quiet machine for the p99 <= 1 ms figure).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def _logged(path: Path) -> dict[str, int]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    if summary is None or summary.statistics is None:
        return {}
    topic = {cid: ch.topic for cid, ch in summary.channels.items()}
    return {topic[c]: n for c, n in summary.statistics.channel_message_counts.items()}


def soak(minutes: float, rate_hz: float = 100.0, log_dir: Path | None = None, library=None) -> dict:
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.lab.bench import _library
    from dyretkit.record import Recorder, base_metadata
    from dyretkit.resources import resource_dir
    from dyretkit.runtime import Runtime, RuntimeConfig
    from dyretkit.runtime.script import load_script

    lib = library if library is not None else _library(None)
    script = load_script(resource_dir("sim") / "scripts" / "demo.yaml")
    cfg = RuntimeConfig(rate_hz=rate_hz)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(log_dir) if log_dir is not None else Path(tmp) / "soak"
        rec = Recorder(run_dir, metadata={**base_metadata(), "benchmark": "soak_runtime"})
        bus = LoopbackBus(realtime=True, control_period_s=cfg.period_s)
        rt = Runtime(lib, bus, cfg, recorder=rec)
        expected = int(round(minutes * 60.0 * rate_hz))
        try:
            with rt:
                def before(t: float) -> None:
                    s = script.at(t % script.end)
                    rt.command(s.speed, s.turn_rate, s.label)

                rt.spin(minutes * 60.0, before=before)
                report = rt.report()
                n = rt.loop.stats.ticks  # the soak's own ticks (the ramp to rest in close() comes after)
        finally:
            rec.close()
        logged = _logged(run_dir / "run.mcap") if rt.recorder.ok else {}
    st = rt.loop.stats
    jit = np.asarray(st.jitter_ns[:n], dtype=np.float64) / 1e3
    comp = np.asarray(st.compute_ns[:n], dtype=np.float64) / 1e3
    return {
        "minutes": minutes,
        "rate_hz": rate_hz,
        "ticks_expected": expected,
        "ticks_run": report["loop"]["ticks"],
        "ticks_skipped": report["loop"]["skipped_ticks"],
        "ticks_with_close": st.ticks,  # plus the ramp to rest and disarm in close(), also logged
        "ticks_logged": logged.get("/joint_setpoints"),
        "overruns": report["loop"]["overruns"],
        "jitter_us": {"p50": float(np.percentile(jit, 50)), "p99": float(np.percentile(jit, 99)),
                      "max": float(jit.max())},
        "compute_us": {"p50": float(np.percentile(comp, 50)), "p99": float(np.percentile(comp, 99)),
                       "max": float(comp.max())},
        "falls": report["falls"],
        "final_state": report["final_state"],
        "logging": report["logging"],
        "library": f"{lib.name} {lib.version} ({len(lib.primitives)} primitives)",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="soak length (default 10)")
    ap.add_argument("--rate", type=float, default=100.0, help="control rate, Hz (default 100)")
    ap.add_argument("--log", metavar="DIR", default=None, help="keep the log here (default: a temp dir)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not args.minutes > 0:
        ap.error("--minutes must be positive")
    r = soak(args.minutes, args.rate, Path(args.log) if args.log else None)
    if args.json:
        print(json.dumps(r, indent=1))
    else:
        j, c = r["jitter_us"], r["compute_us"]
        print(f"soak {r['minutes']:g} min at {r['rate_hz']:g} Hz, real-time loopback + run.mcap; {r['library']}")
        print(f"ticks: expected {r['ticks_expected']}, run {r['ticks_run']}, skipped {r['ticks_skipped']}, "
              f"logged {r['ticks_logged']} (of {r['ticks_with_close']} with the closing ramp); "
              f"overruns {r['overruns']}")
        print(f"jitter: p50 {j['p50']:.0f} us, p99 {j['p99']:.0f} us, max {j['max']:.0f} us; "
              f"compute: p50 {c['p50']:.0f} us, p99 {c['p99']:.0f} us, max {c['max']:.0f} us")
        print(f"falls {r['falls']}, final state {r['final_state']}, logging "
              f"{'ok' if r['logging']['ok'] else 'STOPPED: ' + str(r['logging']['error'])}")
    return 0 if r["logging"]["ok"] and r["final_state"] not in ("fault", "estop") else 1


if __name__ == "__main__":
    sys.exit(main())
