"""A served robot runs for days: the runtime's per-command segments and per-tick timing stay bounded,
while the report still counts and summarises everything (docs/remote.md, "Memory over long sessions")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.runtime import Runtime, RuntimeConfig
from dyretkit.runtime import loop as loop_mod
from dyretkit.runtime.cli import DEFAULT_LIBRARY
from dyretkit.runtime.loop import TimingSamples
from dyretkit.runtime.report import Segment, Segments, tracking_summary


def _run(keep: int, ticks: int, exact: int, monkeypatch) -> Runtime:
    """A lockstep loopback run whose command changes every 5 ticks (a 20 Hz sender at 100 Hz); measured
    from the first tick of each segment, so that every segment has errors to summarise."""
    monkeypatch.setattr(loop_mod, "EXACT_SAMPLES", exact)
    rt = Runtime(PrimitiveLibrary.load(DEFAULT_LIBRARY), LoopbackBus(), RuntimeConfig(settle_s=0.0))
    rt.report_sink.segments = Segments(keep)
    rng = np.random.default_rng(7)
    with rt:
        for i in range(ticks):
            if i % 5 == 0:
                rt.command(float(rng.uniform(0.0, 0.2)), float(rng.uniform(-0.5, 0.5)))
            rt.step()
        report = rt.report()
        rt.final_report, rt.final_count = report, rt.segments.count
    return rt


def test_long_lockstep_run_with_a_varying_command_keeps_bounded_structures(monkeypatch):
    ticks = 1500
    small = _run(keep=40, ticks=ticks, exact=256, monkeypatch=monkeypatch)
    full = _run(keep=10_000, ticks=ticks, exact=10_000, monkeypatch=monkeypatch)
    rep, ref = small.final_report, full.final_report
    # bounded: the kept segments and the exact timing window, whatever the run's length
    assert len(small.segments) == 40 and len(rep["segments"]) == 40
    n = full.final_count
    assert small.final_count == n >= ticks // 5
    assert rep["segments_dropped"] == n - 40 and "segments_dropped" not in ref
    assert len(small.loop.stats.compute_ns.samples) < 256 and len(small.loop.stats.jitter_ns.samples) < 256
    assert len(small.loop.stats.compute_ns) == small.loop.stats.ticks and rep["loop"]["ticks"] == ref["loop"]["ticks"]
    # ... and the report still covers every segment: the same run kept whole gives the same summary
    for k, v in ref["tracking"].items():
        assert math.isfinite(v) and rep["tracking"][k] == pytest.approx(v, rel=1e-9), k
    def same(segs):  # overruns are the loaded machine's (compute > period), not the run's
        return [{k: v for k, v in s.items() if k != "overruns"} for s in segs]

    assert same(rep["segments"]) == same(ref["segments"][-40:])  # the newest, with their indices
    assert rep["segments"][-1]["index"] == n - 1
    assert rep["loop"]["percentiles"].startswith("histogram") and "percentiles" not in ref["loop"]


def test_timing_histogram_keeps_mean_and_max_exact_and_p99_within_a_bucket(monkeypatch):
    monkeypatch.setattr(loop_mod, "EXACT_SAMPLES", 1000)
    rng = np.random.default_rng(3)
    values = rng.lognormal(11, 1.0, 25_000).astype(np.int64)
    t = TimingSamples()
    for v in values:
        t.append(int(v))
    assert not t.exact and len(t.samples) < 1000 and len(t) == len(values)
    mean, p99, top = t.summary_us()
    assert mean == pytest.approx(values.mean() / 1e3, rel=1e-12)
    assert top == values.max() / 1e3
    assert p99 == pytest.approx(np.percentile(values, 99) / 1e3, rel=0.01)


def test_short_runs_report_exactly_as_before():
    t = TimingSamples()
    values = [5, 900, 17, 300_000, 42]
    for v in values:
        t.append(v)
    c = np.array(values, dtype=np.float64) / 1e3
    assert t.summary_us() == (float(c.mean()), float(np.percentile(c, 99)), float(c.max()))
    segs = Segments(keep=10)
    for i in range(3):
        s = Segment(i, "x", float(i), 0.1 * i, 0.0, 0.0)
        s.add(i + 0.5, 0.05 * i, 0.01, None, None)
        segs.append(s)
    dicts = segs.to_dicts()
    assert segs.tracking(dicts) == tracking_summary(dicts) and segs.dropped == 0
