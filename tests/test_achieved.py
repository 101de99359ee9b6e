"""What the runtime measures it achieved (dyretkit.runtime.measure.Achieved): the turn rate from two
headings, the window's averages, and the fall rule with the evaluator's configured limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from estimate_helpers import estimate_of

from dyretkit.evaluate.config import EvalConfig
from dyretkit.runtime.measure import Achieved

MS = 1_000_000


def test_the_turn_rate_is_the_wrapped_change_of_heading_over_the_time_between():
    a = Achieved(4)
    assert a.speed == 0.0 and a.turn_rate == 0.0  # nothing measured yet
    a.add(0, 0.0, 0.1)
    assert not a.valid and a.turn_rate == 0.0 and a.mean_turn_rate == 0.0
    a.add(10 * MS, 0.05, 0.1)
    assert a.valid and a.turn_rate == pytest.approx(5.0, rel=1e-12)
    a.add(30 * MS, 0.05 - 0.2, 0.1)
    assert a.turn_rate == pytest.approx(-10.0, rel=1e-12)
    # across +-pi: 3.1 to -3.1 is a turn of 2 pi - 6.2 = +0.083 rad, not -6.2
    b = Achieved(4)
    b.add(0, 3.1, 0.0)
    b.add(10 * MS, -3.1, 0.0)
    assert b.turn_rate == pytest.approx((2 * math.pi - 6.2) / 0.01, rel=1e-9)
    # the same stamp again is no new tick: no rate from a zero interval
    b.add(10 * MS, -3.0, 0.0)
    assert b.turn_rate == pytest.approx((2 * math.pi - 6.2) / 0.01, rel=1e-9)


@pytest.mark.parametrize("window", [1, 3])
def test_the_averages_are_the_last_window_ticks(window):
    """From the second tick on, the means are of the last `window` speeds and turn rates (each tick's)."""
    rng = np.random.default_rng(4)
    a = Achieved(window)
    speeds, turns, yaw = [], [], 0.0
    for k in range(12):
        speed, step = float(rng.normal()), float(rng.uniform(-0.02, 0.02))
        yaw += step
        a.add(k * 10 * MS, yaw, speed)
        if k:
            speeds.append(speed)
            turns.append(a.turn_rate)
            assert a.turn_rate == pytest.approx(step / 0.01, rel=1e-6)
            assert a.mean_speed == pytest.approx(sum(speeds[-window:]) / len(speeds[-window:]), abs=1e-12)
            assert a.mean_turn_rate == pytest.approx(sum(turns[-window:]) / len(turns[-window:]), abs=1e-9)
            assert a.full == (len(speeds) >= window)
    a.reset_window()
    assert a.mean_speed == 0.0 and a.mean_turn_rate == 0.0 and not a.full
    # the window fills afresh from the next tick, its turn rate from the last heading (no gap)
    a.add(12 * 10 * MS, yaw + 0.01, 0.25)
    assert a.mean_speed == 0.25 and a.mean_turn_rate == pytest.approx(1.0, rel=1e-6)


def test_the_fall_rule_uses_the_configured_knee_height():
    """A knee 4 cm above the floor is down for an evaluator configured with 5 cm, up with the default."""
    cfg = dataclasses.replace(EvalConfig(), knee_min_height_m=0.05)
    est = estimate_of([1.0, 0.0, 0.0, 0.0], 0.4, [0.2, 0.2, 0.04, 0.2])
    assert Achieved(4, cfg).fallen(est) and not Achieved(4).fallen(est)
