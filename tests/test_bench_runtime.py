"""`dyret bench runtime` (dyretkit/lab/bench.py): what it reports of the estimator's cost."""

from __future__ import annotations

import math

import pytest

from dyretkit.estimate.estimator import Estimator
from dyretkit.lab.bench import _library, _print, bench_runtime


def test_the_bench_times_the_estimator_inside_the_tick_and_alone(capsys):
    """Each row carries the estimator's update timed where the runtime's tick calls it (`estimate_in_tick_us`,
    the mean over the walk, and its median) beside the tight loop's `estimate_us`, both against the 100 us
    budget in the text; the timing wrapper is gone after the walk, so the tight loop times the estimator
    alone."""
    rows = bench_runtime(_library(None), seconds=0.3, rates=(100.0,), adapt_rates=(), cpu=True)
    (row,) = rows
    for key in ("estimate_us", "estimate_in_tick_us", "estimate_in_tick_p50_us"):
        assert math.isfinite(row[key]) and row[key] > 0.0, (key, row[key])
    # the estimator is part of the tick: its mean inside the tick is below the tick's mean
    assert row["estimate_in_tick_us"] < row["mean_us"]
    _print(rows)
    out = capsys.readouterr().out
    assert "inside the tick" in out and "alone" in out and "budget of 100 us" in out


def test_the_in_tick_timer_leaves_the_estimators_own_update():
    """The wrapper is the instance's for the walk only: afterwards `update` is the class's method again."""
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.lab.bench import _timed_estimator, _untime_estimator
    from dyretkit.runtime import Runtime, RuntimeConfig

    rt = Runtime(_library(None), LoopbackBus(control_period_s=0.01), RuntimeConfig(rate_hz=100.0))
    with rt:
        times = _timed_estimator(rt)
        for _ in range(5):
            rt.step()
        _untime_estimator(rt)
        rt.step()
    assert len(times) == 5 and all(t > 0 for t in times)
    assert rt.estimator.update.__func__ is Estimator.update
    # an instance's own wrapper (another benchmark's) is put back, not dropped
    calls = []

    def own(*a, **k):
        calls.append(1)
        return Estimator.update(rt.estimator, *a, **k)

    rt.estimator.update = own
    _timed_estimator(rt)
    _untime_estimator(rt)
    assert rt.estimator.update is own


@pytest.mark.realtime
def test_the_can_bench_walks_the_runtime_alone_against_an_emulator_in_another_process(capsys):
    """`dyret bench runtime --can`: the robot's configuration, the runtime in this process and the firmware
    emulator (its MuJoCo robot) in another, over python-can's udp_multicast in real time; the runtime walks
    its three commands, and the row times its ticks and the estimator inside them."""
    from dyretkit.lab.bench import _print_can, bench_runtime_can

    row = bench_runtime_can(_library(None), seconds=1.5)
    assert row["state"] == "walking", row
    assert row["emulator_pid"] != row["runtime_pid"]
    assert row["ticks"] >= 100  # 1.5 s at 100 Hz, and the arming before it
    assert 0.0 < row["estimate_in_tick_us"] < row["mean_us"]
    assert row["jitter_max_us"] >= 0.0 and row["skipped_ticks"] >= 0  # how late the host was, for a fault's reader
    _print_can(row)
    assert "over CAN in real time" in capsys.readouterr().out
