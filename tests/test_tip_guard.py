"""The tip guard (dyretkit/runtime/tip_guard.py, docs/decisions/0022): gaits the condition table shows
falling are not selected, and a gait the estimate's tilt says is tipping the robot is left and avoided.
Real lockstep walks on the loopback robot, a few simulated seconds each."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dyretkit.errors import UserError
from dyretkit.lab.scenario import load_scenario, loopback_bus
from dyretkit.library.loader import load_library
from dyretkit.runtime import RuntimeConfig
from dyretkit.runtime.adaptation import Adaptation
from dyretkit.runtime.runtime import Runtime
from dyretkit.runtime.selection import Selector
from dyretkit.runtime.tip_guard import table_marginal

ROOT = Path(__file__).resolve().parents[1]
DENSE = ROOT / "primitives" / "dyret-default" / "4.0.0"


@pytest.fixture(scope="module")
def dense():
    return load_library(DENSE)


def _walk(lib, scenario: str, speed: float, turn: float, seconds: float, **cfg) -> tuple[dict, list[str]]:
    """A lockstep walk of one command; the report and the gaits switched to, in order."""
    rt = Runtime(lib, loopback_bus(load_scenario(scenario)), RuntimeConfig(**cfg))
    picked: list[str] = []
    inner = rt._switch_to

    def switch(sel, window_s):
        picked.append(sel.primitive.id)
        inner(sel, window_s)

    rt._switch_to = switch  # type: ignore[method-assign]
    with rt:
        rt.command(speed, turn)
        rt.spin(seconds)
        return rt.report(), picked


def test_the_tables_falling_gait_is_not_walked_and_the_robot_stays_up(dense):
    """p0061 falls from rest under the table's short-leg condition; commanded at its label on the short-leg
    robot, the old selection walks it and the robot falls within 6 s; the guard picks another gait."""
    p = dense.by_id("p0061")
    assert p.conditions is not None and p.conditions["short-leg"].fall_rate == 1.0
    off, off_picked = _walk(dense, "short-leg", p.speed, p.turn_rate, 6.0, tip_guard=False)
    assert off_picked[0] == "p0061" and off["falls"] == 1
    on, on_picked = _walk(dense, "short-leg", p.speed, p.turn_rate, 6.0)
    assert on["falls"] == 0 and "p0061" not in on_picked and on_picked
    assert "p0061" in on["tip_guard"]["marginal_in_table"]


def test_a_tilt_beyond_the_guard_leaves_and_avoids_the_gait(dense):
    """A guard set below what a steady gait tilts trips on the first gait: that gait is avoided from then
    on, selection moves to another, and the trip is an event of the run."""
    rep, picked = _walk(dense, "nominal", 0.1, 0.0, 5.0, guard_tilt_rad=0.02)
    g = rep["tip_guard"]
    assert g["trips"] >= 1 and rep["events"]["tip_guard"] == g["trips"]
    first = picked[0]
    assert g["tripped_on"][0] == first
    assert len(picked) >= 2 and first not in picked[1:]
    assert rep["falls"] == 0
    # with the guard off the same walk keeps its gait
    quiet, kept = _walk(dense, "nominal", 0.1, 0.0, 5.0, tip_guard=False)
    assert quiet["tip_guard"] is None and kept == [first]


def test_the_same_walk_is_the_same_run(dense):
    """Deterministic in lockstep: a trip depends on the estimate only."""
    a = _walk(dense, "nominal", 0.1, 0.0, 3.0, guard_tilt_rad=0.02)
    b = _walk(dense, "nominal", 0.1, 0.0, 3.0, guard_tilt_rad=0.02)
    assert a[1] == b[1] and a[0]["tip_guard"] == b[0]["tip_guard"]


def test_selection_and_adaptation_skip_avoided_gaits(dense):
    sel = Selector(dense)
    p = dense.by_id("p0061")
    i = dense.primitives.index(p)
    assert sel.select(p.speed, p.turn_rate).index == i
    avoid = np.zeros(len(dense.primitives), dtype=bool)
    avoid[i] = True
    sel.avoid = avoid
    assert sel.select(p.speed, p.turn_rate).index != i  # the memo keys on the mask: no stale pick
    ad = Adaptation.for_selector(Selector(dense))
    z = sel.normalise(p.turn_rate, p.speed)
    assert ad.choose(z, None, 0.1).index == i
    ad.avoid = avoid
    assert ad.choose(z, None, 0.1).index != i
    # every gait avoided: nothing would be left, so the mask is not applied (selection never goes empty)
    sel.avoid = np.ones(len(dense.primitives), dtype=bool)
    sel.reset()
    assert sel.select(p.speed, p.turn_rate).index == i


def test_the_marginal_set_comes_from_the_table(dense):
    marginal = table_marginal(dense, 0.5)
    worst = [max(c.fall_rate for c in (q.conditions or {}).values()) for q in dense.primitives]
    assert marginal.tolist() == [w >= 0.5 for w in worst] and 0 < marginal.sum() < len(worst) // 10
    assert not table_marginal(dense, None).any()
    old = load_library(ROOT / "primitives" / "dyret-default" / "3.0.0")  # no condition table
    assert not table_marginal(old, 0.5).any()


@pytest.mark.parametrize("bad", [{"guard_tilt_rad": 0.9}, {"guard_tilt_rad": 0.0}, {"avoid_table_falls": 1.5},
                                 {"guard_knee_m": -0.1}])
def test_guard_settings_are_checked(bad):
    with pytest.raises(UserError):
        RuntimeConfig(**bad).validate()


def test_a_trip_on_a_fast_turn_caps_the_turn_rate_a_slow_one_only_its_gait(dense):
    from dyretkit.runtime.tip_guard import TipGuard

    g = TipGuard(dense, 0.3, None, None, turn_margin=0.1, turn_floor=0.3)
    turn = {p.id: abs(p.turn_rate) for p in dense.primitives}
    slow = min((p for p in dense.primitives if abs(p.turn_rate) < 0.2), key=lambda p: abs(p.speed))
    assert g.avoid_gaits([slow.id]) == [slow.id] and g.turn_cap is None
    fast = dense.by_id("p0050")  # -0.734 rad/s: tripped on the payload robot (docs/decisions/0022)
    new = g.avoid_gaits([fast.id])
    cap = abs(fast.turn_rate) - 0.1
    assert g.turn_cap == pytest.approx(cap)
    assert set(new) == {pid for pid, w in turn.items() if w >= cap} and fast.id in new
    assert not any(g.avoid[i] for i, p in enumerate(dense.primitives) if p.id != slow.id and turn[p.id] < cap)
    assert g.stats()["tripped_on"] == [slow.id, fast.id] and g.stats()["avoided"] == len(new) + 1


def test_under_adaptation_leaving_a_tripped_gait_does_not_wait_for_the_cycle_start(dense):
    """Adaptation makes a command's first switch wait for the gait cycle's start (decision 0023); a switch
    away from a gait the guard has just avoided is a safety switch and goes on the tick of the trip, even
    while a new command's first switch is waiting."""
    rt = Runtime(dense, loopback_bus(load_scenario("nominal")), RuntimeConfig(adapt=True, guard_tilt_rad=0.02))
    assert rt.tip_guard is not None
    switches: list[tuple[int, str]] = []
    inner = rt._switch_to

    def switch(sel, window_s):
        switches.append((rt.t_ns, sel.primitive.id))
        inner(sel, window_s)

    rt._switch_to = switch  # type: ignore[method-assign]
    with rt:
        rt.tip_guard.trip_tilt_rad = None  # no trips while the first command walks
        rt.command(0.1, 0.0)
        rt.spin(4.0)
        walking, trips = rt.current_primitive, rt.tip_guard.trips
        period_ns = int(rt.gait_period_s * 1e9)
        rt.command(-0.1, 0.5)  # another gait: its first switch waits for the cycle start ...
        rt.tip_guard.trip_tilt_rad = 0.02  # ... and the guard trips on the gait still walking
        t0 = rt.t_ns
        rt.spin(0.05)
        assert rt.tip_guard.trips == trips + 1 and walking in rt.tip_guard.tripped
        left = [t for t, _ in switches if t > t0]
    assert left and left[0] - t0 <= 20_000_000 < period_ns  # within two ticks, not at the next cycle start
