"""Tests that kill mutants the rest of the suite let live (issue 11; docs/testing.md).

Each test names the hand-made mutation it was written against. They are small and fast on purpose: the
mutation run (mutmut) executes them once per mutant of the safety layer, the selector and the fall rules.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.traces import KNEES, NSENSOR, fallen_mask, first_fall, score
from dyretkit.library.primitive import Primitive, PrimitiveLibrary
from dyretkit.robot import load_meta
from dyretkit.runtime.measure import Achieved
from dyretkit.runtime.safety import CLAMP_KINDS, SafetyLayer
from dyretkit.runtime.selection import Selector

META = load_meta()
PERIOD = 0.01
STEP = META.velocity_limit * PERIOD
RANGES = {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}


# -- safety layer ------------------------------------------------------------------------------------
def _mid() -> np.ndarray:
    return (META.lower + META.upper) / 2.0


def test_lower_joint_limit_is_clamped_without_a_reference():
    """Mutation: `np.clip(q, self.lower, self.upper)` -> no lower bound (the property test starts at rest
    and never walks far enough down to reach a lower limit within its rate limit)."""
    s = SafetyLayer(PERIOD, META)
    out = s.filter(META.lower - 0.5)
    np.testing.assert_array_equal(out, META.lower)
    assert s.counts["joint_limit"] == META.njoints and s.ticks_clamped["joint_limit"] == 1
    out = s.filter(META.upper + 0.5)  # and the upper one, rate-limited from the lower limit
    np.testing.assert_allclose(out, META.lower + STEP)


def test_lower_joint_limit_is_clamped_next_to_the_reference():
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(META.lower)
    out = s.filter(META.lower - 1e-3)  # within one step of the reference: only the limit clamps it
    np.testing.assert_array_equal(out, META.lower)
    assert s.counts == {"nonfinite": 0, "joint_limit": META.njoints, "rate_limit": 0}


def test_reset_reference_is_clamped_into_the_limits():
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(META.lower - 1.0)  # a measured pose beyond the limits (a bad encoder)
    np.testing.assert_array_equal(s.previous, META.lower)
    s.reset_reference(META.upper + 1.0)
    np.testing.assert_array_equal(s.previous, META.upper)
    s.reset_reference(None)
    assert s.previous is None


def test_limit_margin_shrinks_both_limits():
    s = SafetyLayer(PERIOD, META, limit_margin_rad=0.05)
    np.testing.assert_allclose(s.filter(META.lower - 1.0), META.lower + 0.05)
    s = SafetyLayer(PERIOD, META, limit_margin_rad=0.05)
    np.testing.assert_allclose(s.filter(META.upper + 1.0), META.upper - 0.05)
    with pytest.raises(ValueError, match="no range"):
        SafetyLayer(PERIOD, META, limit_margin_rad=float(np.max(META.upper - META.lower)))


def test_nan_joint_holds_the_previous_setpoint_not_rest():
    """Mutation: a non-finite joint takes the rest pose instead of the previous setpoint (the existing test
    used rest as the previous setpoint, so both read the same)."""
    s = SafetyLayer(PERIOD, META)
    away = np.clip(META.rest_pose + 0.5 * STEP, META.lower, META.upper)
    s.reset_reference(away)
    q = away.copy()
    q[[2, 7]] = [np.nan, np.inf]
    out = s.filter(q)
    np.testing.assert_array_equal(out, away)
    assert out[2] != META.rest_pose[2]
    assert s.counts["nonfinite"] == 2 and s.ticks_clamped["nonfinite"] == 1


def test_nan_without_any_reference_goes_to_rest():
    s = SafetyLayer(PERIOD, META)
    q = _mid()
    q[4] = -np.inf
    out = s.filter(q)
    assert out[4] == META.rest_pose[4]
    np.testing.assert_array_equal(np.delete(out, 4), np.delete(_mid(), 4))


def test_rate_limit_is_per_joint_and_symmetric():
    margin = 0.5
    s = SafetyLayer(PERIOD, META, rate_margin=margin)
    mid = _mid()
    s.reset_reference(mid)
    target = mid.copy()
    target[0] += 1.0
    target[1] -= 1.0
    out = s.filter(target)
    step = META.velocity_limit * PERIOD * margin
    assert out[0] == pytest.approx(mid[0] + step[0]) and out[1] == pytest.approx(mid[1] - step[1])
    np.testing.assert_array_equal(out[2:], mid[2:])
    assert s.counts["rate_limit"] == 2
    np.testing.assert_array_equal(s.previous, out)
    out2 = s.filter(out)  # no change asked: no clamp, the same setpoint
    np.testing.assert_array_equal(out2, out)
    assert s.counts == {"nonfinite": 0, "joint_limit": 0, "rate_limit": 2}


def test_filter_does_not_alias_its_input_or_its_state():
    s = SafetyLayer(PERIOD, META)
    q = _mid()
    out = s.filter(q)
    q[0] = 99.0
    out[1] = 99.0
    assert s.previous[0] == _mid()[0] and s.previous[1] == _mid()[1]


def test_clamp_events_name_the_kind_and_the_joints_once_per_tick():
    events = []
    s = SafetyLayer(PERIOD, META, on_event=lambda kind, data: events.append((kind, data)))
    s.reset_reference(_mid())
    q = _mid()
    q[3] = np.nan
    q[5] = META.upper[5] + 1.0
    s.filter(q)
    kinds = [d["kind"] for _, d in events]
    assert all(k == "clamp" for k, _ in events)
    assert kinds == ["nonfinite", "joint_limit", "rate_limit"]
    assert events[0][1]["joints"] == [META.joints[3]]
    assert events[1][1]["joints"] == [META.joints[5]]
    assert events[2][1]["joints"] == [META.joints[5]]
    events.clear()
    s.filter(s.previous.copy())
    assert events == []
    assert set(s.counts) == set(CLAMP_KINDS)


# -- selection ---------------------------------------------------------------------------------------
def _prim(i: int, turn: float, speed: float, fitness: float = 1.0) -> Primitive:
    p = np.zeros((5, META.njoints))
    p[0], p[2], p[3], p[4] = 0.1, 0.25, META.rest_pose, 1.0
    return Primitive(f"p{i}", p, turn, speed, fitness, fitness - 10, "complex")


def _lib(points, fitness=None) -> PrimitiveLibrary:
    fitness = fitness or [1.0] * len(points)
    return PrimitiveLibrary("t", "0.0.1", [_prim(i, t, s, f) for i, ((t, s), f) in
                                           enumerate(zip(points, fitness, strict=True))], dict(RANGES))


def test_a_command_outside_the_box_saturates_even_next_to_a_primitive():
    """Mutation: `saturated = outside or dist > reach` -> `dist > reach` (every existing saturation test also
    commanded something far from every primitive)."""
    sel = Selector(_lib([(0.0, 0.29), (0.0, -0.29)]))
    inside = sel.select(0.29, 0.0)
    assert not inside.saturated and not inside.newly_saturated and inside.primitive.id == "p0"
    just_over = sel.select(0.305, 0.0)  # 0.008 normalised beyond the top edge, 0.025 from p0
    assert just_over.saturated and just_over.newly_saturated and just_over.primitive.id == "p0"
    assert sel.select(0.305, 0.0).saturated and not sel.select(0.305, 0.0).newly_saturated
    low = sel.select(-0.305, 0.0)
    assert low.saturated and low.primitive.id == "p1"
    for speed, turn in ((0.0, 1.01), (0.0, -1.01)):  # each side of the turn-rate axis
        assert Selector(_lib([(0.99, 0.0), (-0.99, 0.0)])).select(speed, turn).saturated


def test_saturation_episode_ends_and_a_new_one_is_reported_again():
    sel = Selector(_lib([(0.0, 0.0)]), reach_radius=0.1)
    assert sel.select(0.0, 0.0).saturated is False
    far = sel.select(0.0, 0.5)  # inside the box but 0.25 normalised from the only primitive
    assert far.saturated and far.newly_saturated
    assert not sel.select(0.0, 0.0).saturated
    assert sel.select(0.0, 0.5).newly_saturated
    sel.reset()
    assert sel.current is None
    assert sel.select(0.0, 0.5).newly_saturated


def test_reach_radius_is_the_boundary_of_saturation():
    lib = _lib([(0.0, 0.0)])
    # speed 0.03 is 0.05 normalised away (width 0.6)
    assert not Selector(lib, reach_radius=0.0501).select(0.03, 0.0).saturated
    assert Selector(lib, reach_radius=0.0499).select(0.03, 0.0).saturated


def test_selection_distance_is_measured_from_the_clipped_target():
    sel = Selector(_lib([(0.0, 0.3)]))
    s = sel.select(5.0, 0.0)
    assert s.distance == pytest.approx(0.0, abs=1e-12)
    s = Selector(_lib([(0.0, 0.0)])).select(0.06, 0.6)  # normalised (0.8, 0.6) from (0.5, 0.5)
    assert s.distance == pytest.approx(np.hypot(0.3, 0.1))


def test_hysteresis_keeps_the_current_until_the_other_is_nearer_by_the_margin():
    sel = Selector(_lib([(0.0, 0.0), (0.0, 0.06)]), tie_tolerance=0.0, hysteresis=0.025)
    assert sel.select(0.0, 0.0).index == 0
    # 0.04 m/s: 0.0667 normalised from p0, 0.0333 from p1: p1 is nearer by 0.033 > 0.025
    assert sel.select(0.04, 0.0).index == 1
    # 0.025 m/s: p0 at 0.0417, p1 at 0.0583: p0 nearer by 0.0167 < 0.025: stay on p1
    assert sel.select(0.025, 0.0).index == 1
    assert sel.select(0.0, 0.0).index == 0


def test_ties_go_to_the_fittest_only_within_the_tolerance():
    lib = _lib([(0.0, 0.0), (0.0, 0.01), (0.0, 0.2)], fitness=[1.0, 2.0, 9.0])
    assert Selector(lib, tie_tolerance=0.02, hysteresis=0.0).select(0.0, 0.0).index == 1
    assert Selector(lib, tie_tolerance=0.01, hysteresis=0.0).select(0.0, 0.0).index == 0
    assert Selector(lib, tie_tolerance=0.0, hysteresis=0.0).select(0.01, 0.0).index == 1
    assert Selector(lib, tie_tolerance=1.0, hysteresis=0.0, neighbours=1).select(0.0, 0.0).index == 0
    assert Selector(lib, tie_tolerance=1.0, hysteresis=0.0, neighbours=3).select(0.0, 0.0).index == 2


def test_normalise_and_denormalise_are_inverse_and_use_each_axis():
    sel = Selector(_lib([(0.0, 0.0)]))
    np.testing.assert_allclose(sel.normalise(1.0, 0.3), [1.0, 1.0])
    np.testing.assert_allclose(sel.normalise(-1.0, -0.3), [0.0, 0.0])
    np.testing.assert_allclose(sel.normalise(0.5, -0.15), [0.75, 0.25])
    assert sel.denormalise(np.array([0.75, 0.25])) == pytest.approx((0.5, -0.15))


def test_pin_keeps_a_primitive_and_reports_its_distance():
    sel = Selector(_lib([(0.0, 0.0), (0.0, 0.3)]))
    z = sel.normalise(0.0, 0.3)
    s = sel.pin(0, z)
    assert s.index == 0 and sel.current == 0 and not s.saturated and not s.newly_saturated
    assert s.distance == pytest.approx(0.5)
    assert sel.pin(0, np.array([0.5, 2.0])).distance == pytest.approx(0.5)  # measured from the clipped target


def test_selector_refuses_bad_libraries():
    from dyretkit.errors import UserError

    with pytest.raises(UserError, match="no primitives"):
        Selector(PrimitiveLibrary("t", "0.0.1", [], dict(RANGES)))
    with pytest.raises(UserError, match="descriptor_ranges"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, 0, 0)], {"speed": (0, 1)}))
    with pytest.raises(UserError, match="low < high"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, 0, 0)], {"turn_rate": (1, 1), "speed": (0, 1)}))
    with pytest.raises(UserError, match="low < high"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, 0, 0)], {"turn_rate": (0, 1), "speed": (1, 0)}))
    with pytest.raises(UserError, match="non-finite"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, np.nan, 0)], dict(RANGES)))


# -- the fall rule: evaluator and runtime ----------------------------------------------------------
CFG = EvalConfig(duration_s=1.0, sample_hz=10.0)


def _upright_samples(n: int = 1, s: int = 10) -> np.ndarray:
    x = np.zeros((n, s, NSENSOR))
    x[..., 2] = 0.4  # chassis height
    x[..., 3] = 1.0  # identity quaternion
    x[..., KNEES.start + 2:KNEES.stop:3] = 0.2  # knee heights
    return x


def test_a_knee_on_the_ground_is_a_fall_in_the_evaluator():
    """Mutation: the fall rule without its knee test (no test had a knee touch while upright)."""
    x = _upright_samples()
    assert not fallen_mask(x, CFG).any()
    knee_col = KNEES.start + 3 * 2 + 2  # z of the third knee
    x[0, 6, knee_col] = CFG.knee_min_height_m - 1e-3
    mask = fallen_mask(x, CFG)
    assert mask[0].tolist() == [k == 6 for k in range(10)]
    assert first_fall(x, CFG).tolist() == [6]
    r = score(x, CFG)
    assert bool(r.fallen[0]) and r.time_upright[0] == pytest.approx(0.6)
    x[0, 6, knee_col] = CFG.knee_min_height_m + 1e-3  # just clear of the ground: upright
    assert not fallen_mask(x, CFG).any()


def _body(knees=None, z=0.4, q=(1.0, 0.0, 0.0, 0.0)):
    from estimate_helpers import estimate_of

    return estimate_of(np.asarray(q), z, knees)


def test_a_knee_on_the_ground_is_a_fall_in_the_runtime():
    """The runtime's copy of the rule read tilt and height only; now it reads the estimate, whose knee
    heights come from the leg kinematics and the estimated height."""
    a = Achieved(10)
    assert not a.fallen(_body([0.2, 0.2, 0.2, 0.2]))
    assert a.fallen(_body([0.2, 0.2, EvalConfig().knee_min_height_m - 1e-3, 0.2]))
    assert a.fallen(_body(None, z=EvalConfig().min_height_m - 1e-3))
    assert a.fallen(_body([0.2] * 4, q=(np.cos(0.45), np.sin(0.45), 0.0, 0.0)))  # rolled 0.9 rad > 0.785


def test_the_loopback_body_reports_the_evaluators_knee_heights():
    bus = LoopbackBus()
    with bus:
        body = bus.body()
        sensed = bus.robot.data.sensordata[KNEES][2::3]
        np.testing.assert_allclose(body.knee_heights, sensed, atol=1e-9)
        assert body.knee_heights.shape == (4,) and np.all(body.knee_heights > EvalConfig().knee_min_height_m)


# -- the evolver's mutation ----------------------------------------------------------------------------
class _OneElite:
    """What the emitter reads of an archive: one elite, every gene at 0.5 (far from the [0, 1] clip)."""

    empty = False
    dtypes = {"solution": np.float64}

    def __init__(self, dim: int):
        self.dim = dim

    def data(self, fields):
        return {"index": np.array([7]), "solution": np.full((1, self.dim), 0.5)}


def _emitter(sigma: float, probability: float, batch: int = 4000):
    from dyretkit.evolve import load_config
    from dyretkit.evolve.emitter import StageMutationEmitter
    from dyretkit.evolve.plan import StagePlan

    plan = StagePlan.from_config(load_config("quick"))
    em = StageMutationEmitter(_OneElite(plan.solution_dim), plan, sigma=sigma, probability=probability,
                              batch=batch, init=10, rng=np.random.default_rng(3))
    return plan, em


def test_mutation_noise_has_the_configured_sigma():
    """Mutation: the emitter's sigma divided by 10 (no test measured the size of a mutation)."""
    plan, em = _emitter(sigma=0.1, probability=1.0)
    genes = plan.project(0, em.ask())
    assert genes.shape == (4000, plan.layouts[0].size)
    delta = genes - 0.5
    assert np.std(delta) == pytest.approx(0.1, rel=0.05)
    assert abs(np.mean(delta)) < 0.01
    assert np.all((genes >= 0.0) & (genes <= 1.0))


def test_mutation_probability_leaves_the_other_genes_alone():
    plan, em = _emitter(sigma=0.1, probability=0.25)
    delta = plan.project(0, em.ask()) - 0.5
    assert np.mean(delta != 0.0) == pytest.approx(0.25, abs=0.02)
    assert np.std(delta[delta != 0.0]) == pytest.approx(0.1, rel=0.05)


# -- safety layer: survivors of the first mutmut run ------------------------------------------------------
def test_a_margin_of_half_the_range_leaves_no_range():
    half = float(np.min(META.upper - META.lower)) / 2.0
    with pytest.raises(ValueError, match=r"^limit margin leaves no range$"):
        SafetyLayer(PERIOD, META, limit_margin_rad=half)
    SafetyLayer(PERIOD, META, limit_margin_rad=half * 0.99)


def test_the_layer_uses_the_model_it_is_given():
    import dataclasses

    narrow = dataclasses.replace(META, lower=META.lower / 2, upper=META.upper / 2)
    s = SafetyLayer(PERIOD, narrow)
    np.testing.assert_allclose(s.filter(META.upper), META.upper / 2)
    assert s.meta is narrow


def test_ticks_clamped_counts_every_tick():
    s = SafetyLayer(PERIOD, META)
    for _ in range(3):
        s.filter(META.upper + 1.0)
    assert s.ticks_clamped["joint_limit"] == 3 and s.counts["joint_limit"] == 3 * META.njoints


def test_filter_never_writes_into_the_callers_array():
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(_mid())
    q = _mid()
    q[0] = np.nan
    q[1] = 99.0
    out = s.filter(q)
    assert np.isnan(q[0]) and q[1] == 99.0
    assert out[0] == _mid()[0]


def test_filter_flattens_any_shape_to_one_setpoint_per_joint():
    s = SafetyLayer(PERIOD, META)
    out = s.filter(_mid().reshape(3, 4))
    assert out.shape == (META.njoints,)
    np.testing.assert_array_equal(out, _mid())


def test_a_float32_setpoint_with_a_nan_holds_the_previous_setpoint_exactly():
    """The layer computes in float64 whatever the caller's dtype: a NaN joint takes the previous setpoint
    bit for bit, not its float32 rounding."""
    s = SafetyLayer(PERIOD, META)
    prev = _mid() + 0.1234567890123
    s.reset_reference(prev)
    q = prev.astype(np.float32)
    q[0] = np.nan
    out = s.filter(q)
    assert out.dtype == np.float64
    assert out[0] == prev[0]
    np.testing.assert_array_equal(out[1:], prev[1:].astype(np.float32).astype(np.float64))


# -- selection: survivors of the first mutmut run ------------------------------------------------------
UNIT = {"turn_rate": (-1.0, 1.0), "speed": (0.0, 1.0)}  # widths 2 and 1: exact binary fractions


def _unit_lib(points, fitness=None) -> PrimitiveLibrary:
    fitness = fitness or [1.0] * len(points)
    return PrimitiveLibrary("u", "0.0.1", [_prim(i, t, s, f) for i, ((t, s), f) in
                                           enumerate(zip(points, fitness, strict=True))], dict(UNIT))


def test_selector_defaults():
    """The documented defaults (docs/runtime.md): reach 0.1, tie tolerance 0.01, the 8 nearest."""
    sel = Selector(_unit_lib([(0.0, 0.5)]))
    assert not sel.select(0.59, 0.0).saturated  # 0.09 from the only primitive
    assert Selector(_unit_lib([(0.0, 0.5)])).select(0.61, 0.0).saturated  # 0.11
    near = _unit_lib([(0.0, 0.5), (0.0, 0.508)], fitness=[1.0, 2.0])
    assert Selector(near).select(0.5, 0.0).index == 1  # 0.008 apart: a tie, the fitter wins
    far = _unit_lib([(0.0, 0.5), (0.0, 0.512)], fitness=[1.0, 2.0])
    assert Selector(far).select(0.5, 0.0).index == 0  # 0.012 apart: no tie
    # ten primitives within the tie tolerance, fitter the farther: only the 8 nearest are candidates
    crowd = _unit_lib([(0.0, 0.5 + 0.0005 * i) for i in range(10)], fitness=[float(i) for i in range(10)])
    assert Selector(crowd).select(0.5, 0.0).index == 7
    assert Selector(crowd, neighbours=9).select(0.5, 0.0).index == 8


def test_the_message_for_missing_ranges_says_what_is_expected():
    from dyretkit.errors import UserError

    with pytest.raises(UserError, match=r"descriptor_ranges needs turn_rate and speed as \(low, high\)$"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, 0, 0)], {"turn_rate": (0, 1)}))
    with pytest.raises(UserError, match="low < high"):
        Selector(PrimitiveLibrary("t", "0.0.1", [_prim(0, 0, 0)], {"turn_rate": (0, 1), "speed": (0.5, 0.5)}))


def test_the_first_selection_beyond_reach_is_reported():
    s = Selector(_unit_lib([(0.0, 0.5)])).select(0.9, 0.0)
    assert s.saturated is True and s.newly_saturated is True


def test_pin_returns_the_pinned_primitive_unsaturated():
    lib = _unit_lib([(0.0, 0.25), (0.0, 0.75)])
    sel = Selector(lib)
    s = sel.pin(1, np.array([0.5, -1.0]))  # measured from the clipped target (0.5, 0.0)
    assert s.primitive is lib.primitives[1]
    assert s.saturated is False and s.newly_saturated is False
    assert s.distance == pytest.approx(0.75)


def test_a_target_below_the_box_is_clipped_to_its_lower_edge():
    lib = _unit_lib([(0.0, 0.0), (0.0, 0.3)])
    s = Selector(lib, tie_tolerance=0.0).select(-0.5, 0.0)
    assert s.index == 0 and s.saturated and s.distance == pytest.approx(0.0)
    s = Selector(_unit_lib([(-1.0, 0.5)])).select(0.5, -3.0)
    assert s.distance == pytest.approx(0.0) and s.saturated


def test_the_edges_of_the_box_are_inside():
    lib = _unit_lib([(-1.0, 0.0), (1.0, 1.0)])
    for speed, turn in ((0.0, -1.0), (1.0, 1.0)):  # normalised exactly 0 and exactly 1
        s = Selector(lib).select(speed, turn)
        assert not s.saturated and s.distance == 0.0


def test_a_target_exactly_at_the_reach_radius_is_reached():
    lib = _unit_lib([(0.0, 0.5)])
    assert not Selector(lib, reach_radius=0.25).select(0.75, 0.0).saturated
    assert Selector(lib, reach_radius=0.2499).select(0.75, 0.0).saturated


def test_hysteresis_keeps_the_current_on_an_exact_tie():
    lib = _unit_lib([(0.0, 0.25), (0.0, 0.75)], fitness=[1.0, 2.0])
    sel = Selector(lib, tie_tolerance=0.0, hysteresis=0.0)
    assert sel.select(0.25, 0.0).index == 0
    assert sel.select(0.5, 0.0).index == 0  # both 0.25 away; the fitter p1 does not take over
    assert Selector(lib, tie_tolerance=0.0, hysteresis=0.0).select(0.5, 0.0).index == 1  # fresh: fitness


# -- safety layer: the plain-float fast path and the `previous` property (the cost pass, 2026-12-24) ------
def test_the_reference_read_back_is_the_layers_own_and_follows_every_change():
    """Mutations: the cached array kept across a tick or a new reference (`_previous_array = None` made
    another value), the array left writable, `None` read back as an array of None."""
    s = SafetyLayer(PERIOD, META)
    assert s.previous is None
    first = s.filter(_mid())
    ref = s.previous
    assert ref.tobytes() == first.tobytes() and s.previous is ref  # made once, kept while nothing changes
    with pytest.raises(ValueError, match="read-only"):
        ref[0] = 99.0
    second = s.filter((_mid() + 0.001).tolist())  # the plain-float path moves the reference too
    assert s.previous.tobytes() == second.tobytes() != first.tobytes()
    s.previous = META.rest_pose  # the setter moves it
    assert s.previous.tobytes() == META.rest_pose.tobytes()
    s.reset_reference(None)
    assert s.previous is None


def test_integers_are_filtered_as_floats_through_either_path():
    """Mutations of the fast path's gate (`type(...) is list`, `== _FLOAT`, their `and`s): a list of ints or
    an integer array would be clamped as ints and come out as an integer setpoint; and the setter's
    `dtype=np.float64`: an integer reference would read back as ints. Every joint of the model can be 0."""
    assert np.all(META.lower < 0.0) and np.all(META.upper > 0.0)
    for setpoint in ([0] * META.njoints, np.zeros(META.njoints, dtype=np.int64)):
        s = SafetyLayer(PERIOD, META)
        out = s.filter(setpoint)
        assert out.dtype == np.float64 and s.previous.dtype == np.float64
        assert out.tobytes() == np.zeros(META.njoints).tobytes()
    s = SafetyLayer(PERIOD, META)
    s.previous = np.zeros(META.njoints, dtype=np.int64)
    assert s.previous.dtype == np.float64 and s.previous.tobytes() == np.zeros(META.njoints).tobytes()


def test_a_list_of_plain_floats_with_a_nan_holds_the_reference_or_rest():
    """Mutations of the fast path's non-finite branch (`None if finite` turned round, the held values)."""
    s = SafetyLayer(PERIOD, META)
    q = _mid().tolist()
    q[2], q[9] = float("nan"), float("-inf")
    out = s.filter(q)  # no reference: rest
    assert out[2] == META.rest_pose[2] and out[9] == META.rest_pose[9]
    assert math.isnan(q[2])  # the caller's list is not written
    s.reset_reference(_mid() + 0.01)
    out = s.filter(q)
    assert out[2] == _mid()[2] + 0.01 and out[9] == _mid()[9] + 0.01
    assert s.counts["nonfinite"] == 4 and s.ticks_clamped["nonfinite"] == 2


@pytest.mark.parametrize("held", [False, True])
def test_a_non_finite_joint_of_a_new_reference_keeps_the_old_one_inside_the_limits(held):
    """Mutations of the setter's non-finite branch: the count, the held reference (`is not None`), the clip
    into the (margin-narrowed) limits. With a 0.5 rad margin the rest pose's -1.2 rad joints are outside."""
    s = SafetyLayer(PERIOD, META, limit_margin_rad=0.5)
    start = np.clip(META.rest_pose + 0.01, s.lower, s.upper)
    if held:
        s.previous = start
    bad = np.full(META.njoints, 0.25)
    bad[[2, 5]] = [np.nan, np.inf]
    s.previous = bad
    expect = start if held else np.clip(META.rest_pose, s.lower, s.upper)
    assert META.rest_pose[2] < s.lower[2] and META.rest_pose[5] < s.lower[5]
    assert s.previous[2] == expect[2] and s.previous[5] == expect[5] and s.previous[0] == 0.25
    assert s.counts["nonfinite"] == 2 and s.ticks_clamped["nonfinite"] == 1


# -- selection: the cost pass's search (allowed points kept by the avoid mask, costs reused; 2026-12-24) --
def test_the_avoid_mask_is_read_as_it_is_now_and_avoiding_every_gait_avoids_none():
    """Mutations of `_allowed_points`: its memo read when the mask's contents changed (`==` made `!=`), the
    "some but not all avoided" test (`and`/`or`, `not` dropped), the coordinates (`[:, 0]`/`[:, 1]`)."""
    lib = _unit_lib([(0.0, 0.0), (0.0, 0.5), (-1.0, 1.0)])
    sel = Selector(lib, tie_tolerance=0.0, hysteresis=0.0)
    sel.avoid = np.zeros(3, dtype=bool)
    assert sel.select(0.0, 0.0).index == 0
    sel.avoid[0] = True  # in place, as the tip guard does: the next search reads it
    s = sel.select(0.0, 0.0)
    assert s.index == 1 and s.distance == 0.5
    sel.avoid[:] = True  # every gait avoided: none is
    assert sel.select(0.0, 0.0).index == 0
    sel.avoid[:] = [False, True, False]
    s = sel.select(1.0, -1.0)  # normalised (0, 1): p2, on it
    assert s.index == 2 and s.distance == 0.0
    s = sel.select(0.4, 0.0)  # normalised (0.5, 0.4): p0 0.4 away, p2 about 0.78, p1 avoided
    assert s.index == 0 and s.distance == pytest.approx(0.4)
    sel.avoid = None
    assert sel.select(0.4, 0.0).index == 1


def _spread_lib(rows) -> PrimitiveLibrary:
    """Gaits with exact costs: no spread, so the cost is the distance plus the fall rate."""
    from dyretkit.library import Spread

    return PrimitiveLibrary("u", "0.0.1", [
        Primitive(f"p{i}", _prim(i, t, s).params, t, s, f, f - 10, "complex", spread=Spread(4, fall, 0.0, 0.0))
        for i, (t, s, f, fall) in enumerate(rows)], dict(UNIT))


def test_cost_hysteresis_keeps_the_current_on_an_exact_tie_and_from_outside_the_candidates():
    """Mutations of `_by_cost`: `<=` made `<` against the hysteresis; the current gait looked up among the
    candidates when it is not one (`in`/`not in`); the distance returned for a kept gait (its cost, the
    best's distance); `cost()` giving the distance."""
    # two gaits 0.25 from the middle, the second the fitter: a tie the current keeps with no hysteresis
    sel = Selector(_spread_lib([(0.0, 0.25, 1.0, 0.0), (0.0, 0.75, 2.0, 0.0)]), tie_tolerance=0.0,
                   hysteresis=0.0, reliability_margin=0.0)
    assert sel.select(0.25, 0.0).index == 0
    s = sel.select(0.5, 0.0)
    assert s.index == 0 and s.distance == 0.25
    # the current gait farther than the reliability margin: not a candidate, kept by the hysteresis
    sel = Selector(_spread_lib([(0.0, 0.0, 1.0, 0.1), (0.0, 0.5, 1.0, 0.05)]), hysteresis=1.0,
                   reliability_margin=0.0)
    assert sel.select(0.0, 0.0).index == 0
    s = sel.select(0.5, 0.0)
    assert s.index == 0 and s.distance == 0.5  # its distance, not its cost (0.6)
    assert float(sel.cost(0, sel.normalise(0.0, 0.5))) == 0.6
    sel.avoid = np.array([True, False])  # an avoided current is not kept
    s = sel.select(0.5, 0.0)
    assert s.index == 1 and s.distance == 0.0  # its distance, not its cost (0.05)


@pytest.mark.parametrize("reference", [False, True])
def test_a_setpoint_of_the_wrong_length_is_refused_not_cut_short(reference):
    """Mutation: the clamping loops' `zip(..., strict=True)` made lax, which would send the first 11 joints
    of an 11-joint setpoint and leave the twelfth without one."""
    s = SafetyLayer(PERIOD, META)
    if reference:
        s.reset_reference(_mid())
    for short in (np.zeros(META.njoints - 1), [0.0] * (META.njoints - 1)):
        with pytest.raises(ValueError):
            s.filter(short)


def test_a_target_given_as_any_sequence_is_picked_as_its_float64_array():
    """Mutations of `select_normalised`'s fast read (`tolist()` of a 1-D float64 array, `float()` of each
    element otherwise): its gate's `and`s made `or`, `is` made `is not`, `float(None)`; a list, a tuple and
    a float32 array are read as the same target."""
    lib = _unit_lib([(0.0, 0.0), (0.0, 0.5), (-1.0, 1.0)])
    want = Selector(lib).select_normalised(np.array([0.5, 0.375]))
    assert want.index == 1 and want.distance == 0.125
    for z in ([0.5, 0.375], (0.5, 0.375), np.array([0.5, 0.375], dtype=np.float32)):
        got = Selector(lib).select_normalised(z)
        assert (got.index, got.distance, got.saturated) == (want.index, want.distance, want.saturated)


def test_a_turn_beyond_the_box_is_clipped_to_its_upper_edge():
    """Mutation: the memo key's clip of the turn rate at 2.0 instead of 1.0 (measured from the unclipped
    target); the speed's edge is `test_a_target_below_the_box...`'s and the reach tests'."""
    lib = _unit_lib([(1.0, 0.5), (-1.0, 0.5)])
    s = Selector(lib).select(0.5, 3.0)  # normalised turn 2: clipped to 1, on p0
    assert s.index == 0 and s.distance == 0.0 and s.saturated


def test_when_every_gait_is_avoided_the_current_keeps_its_hysteresis():
    """Mutation: `_allowed`'s "unless every gait is avoided" dropped, so with every gait avoided the current
    one loses the hysteresis it has when none is."""
    lib = _unit_lib([(0.0, 0.4), (0.0, 0.6)])
    sel = Selector(lib, tie_tolerance=0.0, hysteresis=0.05)
    assert sel.select(0.4, 0.0).index == 0
    sel.avoid = np.ones(2, dtype=bool)
    assert sel.select(0.52, 0.0).index == 0  # p1 0.04 nearer: within the hysteresis
    assert sel.select(0.6, 0.0).index == 1


@pytest.mark.parametrize("k", [1, 2, 8])
def test_the_k_nearest_are_the_k_nearest_for_any_k(k):
    """Mutation: `np.argpartition(d2, k - 2)` for `k - 1`, which keeps only the k-1 nearest in place and
    takes the k-th from anywhere: with k = 1 on a library of a few hundred gaits (numpy's introselect; on
    small arrays and for k >= 2 its partition happens to leave the k-th in place too)."""
    rng = np.random.default_rng(4)
    pts = [(float(t), float(s)) for t, s in zip(rng.uniform(-1, 1, 400), rng.uniform(0, 1, 400), strict=True)]
    sel = Selector(_unit_lib(pts), neighbours=k)
    for z in rng.uniform(0, 1, (50, 2)):
        dist, idx = sel.nearest(z)
        d = np.hypot(*(sel.points - z).T)
        assert idx.tolist() == np.argsort(d, kind="stable")[:k].tolist()
        np.testing.assert_allclose(dist, d[idx], rtol=0, atol=1e-15)


def test_a_gaits_spread_is_its_two_stds_normalised_by_each_axis():
    """Mutations of the spread's normalisation (`/ width` made `* width`, one axis twice) and of the
    weights' defaults (1.0): turn std 0.8 rad/s of a 2 rad/s range, speed std 0.3 of 1 m/s -> hypot 0.5."""
    from dyretkit.library import Spread

    lib = PrimitiveLibrary("u", "0.0.1", [Primitive("p0", _prim(0, 0.0, 0.5).params, 0.0, 0.5, 1.0, -9.0,
                                                    "complex", spread=Spread(4, 0.25, 0.3, 0.8))], dict(UNIT))
    sel = Selector(lib)
    assert sel.spread is not None and sel.fall_rate is not None
    assert sel.spread[0] == pytest.approx(0.5) and sel.fall_rate[0] == 0.25
    assert float(sel.cost(0, np.array([0.5, 0.5]))) == pytest.approx(0.75)


def test_clamp_events_name_the_joints_without_a_reference_too():
    """Mutation: the joint-limit clamp of the first setpoint (no reference yet) recording `None` for the
    joint's index: the counts stay right, the event's joint names do not."""
    events = []
    s = SafetyLayer(PERIOD, META, on_event=lambda kind, data: events.append(data))
    q = _mid()
    q[6] = META.lower[6] - 1.0
    s.filter(q.tolist())
    assert events == [{"kind": "joint_limit", "joints": [META.joints[6]]}]
