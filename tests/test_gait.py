"""The spline and the genome layouts: shape of the curve, the tie of genes to joints, upgrades."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dyretkit.errors import UserError
from dyretkit.gait import builtin_layout, setpoints, upgrade_genes
from dyretkit.gait.layout import layout_from_spec
from dyretkit.gait.spline import AMPLITUDE, DUTY, OFFSET, PERIOD, PHASE
from dyretkit.robot import load_meta
from dyretkit.userdata import finite_range


def test_spline_is_piecewise_linear_with_the_duty_cycle():
    p = np.zeros((5, 12))
    p[AMPLITUDE], p[PHASE], p[DUTY], p[OFFSET], p[PERIOD] = 0.4, 0.0, 0.25, 1.0, 2.0
    t = np.array([0.0, 0.25, 0.5, 1.0, 1.5, 2.0])
    q = setpoints(p, t)[:, 0]
    # rises from o-A to o+A over the first quarter period (0.5 s), falls back over the rest
    assert q == pytest.approx([0.6, 1.0, 1.4, 1.4 - 0.8 * (0.5 / 1.5), 1.4 - 0.8 * (1.0 / 1.5), 0.6])


def test_phase_shifts_the_curve():
    L = builtin_layout("simple")
    p = L.params(np.array([0.9, 0.1, 0.7]))
    t = np.linspace(0, 3, 301)
    q = setpoints(p, t)
    # fr has phase 0.75: its curve equals fl's curve shifted by 0.75 s (period 1 s), apart from offset sign
    fl = q[:, 1] - p[3, 1]
    fr = q[:, 4] - p[3, 4]
    shift = 75
    assert np.allclose(fr[shift:], fl[:-shift], atol=1e-12)


def test_batch_and_time_vectorisation_agree_with_scalar_calls():
    L = builtin_layout("complex")
    g = np.random.default_rng(3).random((4, 12))
    p = L.params(g)
    t = np.array([0.0, 0.013, 0.7, 4.2])
    q = setpoints(p, t)
    assert q.shape == (4, 4, 12)
    for i in range(4):
        for k, tk in enumerate(t):
            assert np.array_equal(q[i, k], setpoints(p[i], tk))


def test_layout_sizes_and_ties():
    meta = load_meta()
    s, m, c = (builtin_layout(n) for n in ("simple", "medium", "complex"))
    assert (s.size, m.size, c.size) == (3, 6, 12)
    p = m.params(np.array([0.1, 0.2, 0.3, 0.7, 0.8, 0.9]))
    amp = p[AMPLITUDE]
    left = [meta.joint_index(f"{leg}_j1") for leg in ("fl", "bl")]
    right = [meta.joint_index(f"{leg}_j1") for leg in ("fr", "br")]
    assert amp[left[0]] == amp[left[1]] != amp[right[0]] == amp[right[1]]
    # the fixed values are the paper's
    assert np.allclose(p[PHASE].reshape(4, 3)[:, 0], [0.0, 0.75, 0.5, 0.25])
    assert np.allclose(p[DUTY], 0.25)
    assert np.allclose(p[OFFSET], meta.rest_pose)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=3, max_size=3))
def test_upgrades_keep_every_setpoint(genes):
    s, m, c = (builtin_layout(n) for n in ("simple", "medium", "complex"))
    g = np.array(genes)
    t = np.linspace(0, 5, 97)
    ref = setpoints(s.params(g), t)
    gm = upgrade_genes(s, m, g)
    gc = upgrade_genes(m, c, gm)
    assert np.array_equal(setpoints(m.params(gm), t), ref)
    assert np.array_equal(setpoints(c.params(gc), t), ref)
    assert np.array_equal(setpoints(c.params(upgrade_genes(s, c, g)), t), ref)


def test_every_layout_stays_inside_the_joint_limits():
    meta = load_meta()
    for name in ("simple", "medium", "complex"):
        L = builtin_layout(name)
        for corner in (np.zeros(L.size), np.ones(L.size)):
            p = L.params(corner)
            q = setpoints(p, np.linspace(0, 1, 401))
            assert np.all(q >= meta.lower - 1e-12) and np.all(q <= meta.upper + 1e-12)


def test_a_config_can_free_phase_and_period_and_upgrade_into_it():
    meta = load_meta()
    custom = layout_from_spec("phase-free", [
        {"param": "amplitude", "joints": [f"{leg}_j{k}" for leg in meta.legs], "range": rng}
        for k, rng in enumerate([[-0.25, 0.25], [-0.5, 0.5], [-0.35, 0.35]])
    ] + [{"param": "phase", "joints": ["fr_j0", "fr_j1", "fr_j2"], "range": [0.0, 1.0]},
         {"param": "period", "joints": list(meta.joints), "range": [0.5, 2.0]}])
    s = builtin_layout("simple")
    g = np.array([0.3, 0.6, 0.9])
    up = upgrade_genes(s, custom, g)
    assert up.shape == (5,)
    t = np.linspace(0, 3, 50)
    assert np.array_equal(setpoints(custom.params(up), t), setpoints(s.params(g), t))
    assert up[3] == pytest.approx(0.75) and up[4] == pytest.approx(1.0 / 3.0)


def test_downgrade_that_would_change_behaviour_is_refused():
    m, s = builtin_layout("medium"), builtin_layout("simple")
    with pytest.raises(UserError, match="ties joints"):
        upgrade_genes(m, s, np.array([0.1, 0.2, 0.3, 0.7, 0.8, 0.9]))


def test_a_range_is_two_finite_numbers_low_below_high():
    """One reading of `[low, high]` for gene ranges and descriptor ranges (`userdata.finite_range`)."""
    assert finite_range([0, 1.5]) == (0.0, 1.5)
    for bad in ([1, 0], [0, 0], [0, float("inf")], [0, float("nan")], [True, 2], [0], [0, 1, 2], "0,1",
                None, [0, "1"], [0, 10**400]):
        assert finite_range(bad) is None, bad
    with pytest.raises(UserError, match=r"genes\[0\]: range must be \[low, high\]"):
        layout_from_spec("x", [{"param": "amplitude", "joints": ["fl_j0"], "range": [0.3, 0.1]}])


def test_bad_layout_specs_are_refused():
    with pytest.raises(UserError, match=r"genes\[0\]: unknown gait parameter"):
        layout_from_spec("x", [{"param": "stiffness", "joints": ["fl_j0"], "range": [0, 1]}])
    with pytest.raises(UserError, match="joints must be"):
        layout_from_spec("x", [{"param": "amplitude", "joints": ["fl_j9"], "range": [0, 1]}])
    with pytest.raises(UserError, match="duty range"):
        layout_from_spec("x", [{"param": "duty", "joints": ["fl_j0"], "range": [0, 1]}])


def test_one_parameter_set_at_one_time_is_the_vectorised_spline_bit_for_bit():
    """The runtime's tick (one primitive, one time) takes the plain-float path; it gives the vectorised
    path's bits, with bad values too: NaN and infinite parameters, a zero or subnormal period, duty 0 and
    1, negative and huge times."""
    import warnings

    from dyretkit.gait import spline

    rng = np.random.default_rng(0)
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0, 1e300, 5e-324]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's own inf/nan on the bad values
        for k in range(3000):
            p, t = _random_gait(rng, k, special)
            if k % 5 == 0:
                p[DUTY, rng.integers(12)] = float(k % 2)
            want = setpoints(p[None], np.array([t]))[0, 0]  # the batch path
            got = setpoints(p, t)
            assert np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))
            if not np.any(p[PERIOD] == 0.0):
                assert np.array_equal(spline._one(p, t), want, equal_nan=True)


def _random_gait(rng, k: int, special: list[float]) -> tuple[np.ndarray, float]:
    """The k-th fuzz case: random parameters (every third with one special value somewhere) and a time
    among random, signed zeros, huge and whole quarter cycles."""
    p = rng.uniform(-2, 2, (5, 12))
    p[DUTY] = rng.uniform(0, 1, 12)
    p[PERIOD] = rng.uniform(0.2, 3, 12)
    if k % 3 == 0:
        p[rng.integers(5), rng.integers(12)] = special[k % len(special)]
    t = float([rng.uniform(-5, 50), 0.0, -0.0, 1e9, 0.25 * rng.integers(0, 30)][k % 5])
    return p, t


def test_the_columns_path_is_one_of_rows_bit_for_bit_or_hands_back():
    """The tick's spline on pre-read columns (duties in (0, 1)) gives `one_of_rows`'s bits, signed zeros
    included, or raises the errors its caller hands back to `one_of_rows` with (a non-finite cycle phase, a
    zero period); a duty of 0 or 1 or NaN gets no columns at all."""
    import math

    from dyretkit.gait import spline

    rng = np.random.default_rng(1)
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, 5e-324, -1e-300]
    handed_back = 0
    for k in range(3000):
        p, t = _random_gait(rng, k, special)
        rows = p.tolist()
        cols = spline.columns(rows)
        if not all(0.0 < d < 1.0 for d in rows[DUTY]):
            assert cols is None
            continue
        assert cols is not None
        try:
            got = spline.one_of_columns(cols, t)
        except (OverflowError, ValueError, ZeroDivisionError):
            handed_back += 1
            tau = [t / q - ph if q != 0 else math.inf for q, ph in zip(rows[PERIOD], rows[PHASE], strict=True)]
            assert not all(math.isfinite(x) for x in tau)  # only where one_of_rows takes numpy's way
            continue
        want = spline.one_of_rows(rows, t)
        assert np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))
    assert handed_back > 0
