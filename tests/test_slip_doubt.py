"""Slip doubt (docs/decisions/0030-slip-doubt.md): the estimate says how far it believed its speed (the
filter's horizontal velocity variance, `Estimate.speed_var`), `Achieved` averages it over the gait cycle a
sample is taken of, and adaptation learns a cycle read through sliding feet with a noise of its own, which
more cycles of the same gait do not reduce, and prefers the gait read more surely. The truth has no doubt."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from estimate_helpers import estimate_of

from dyretkit.errors import UserError
from dyretkit.library.loader import load_library
from dyretkit.runtime.adaptation import Adaptation, AdaptConfig, _digest
from dyretkit.runtime.measure import Achieved
from dyretkit.runtime.selection import Selector

SHIPPED = Path(__file__).resolve().parents[1] / "primitives" / "dyret-default"
MS = 1_000_000


@pytest.fixture(scope="module")
def lib():
    return load_library(SHIPPED)


def _fresh(lib, **kw) -> Adaptation:
    return Adaptation.for_selector(Selector(lib), AdaptConfig(**kw))


def test_achieved_averages_the_estimates_speed_std_over_the_window():
    a = Achieved(2)
    for k, var in enumerate((0.0, 0.03 ** 2, 0.05 ** 2, float("nan"))):
        a.update(dataclasses.replace(estimate_of((1.0, 0.0, 0.0, 0.0), 0.2, t_ns=k * 10 * MS), speed_var=var))
    # the first tick gives no rate (nothing averaged), then the last two: 0.05 and a NaN read as 0
    assert a.mean_speed_std == pytest.approx(0.025, rel=1e-12)
    a.reset_window()
    assert a.mean_speed_std == 0.0
    a.add(50 * MS, 0.0, 0.1)  # a measure of the truth: no std
    assert a.mean_speed_std == 0.0


def test_the_estimators_speed_var_is_its_horizontal_velocity_variance_and_the_truth_has_none():
    from dyretkit.estimate.estimator import Estimator
    from dyretkit.lab.truth_state import truth_estimate
    from dyretkit.robot.state import BodyState, JointState

    est = Estimator()
    q = np.array([0.0, 0.5, -1.0] * 4)
    e = est.update(0, 0.01, JointState(0, q, np.zeros(12), np.zeros(12)), None)
    e = est.update(10 * MS, 0.01, JointState(10 * MS, q, np.zeros(12), np.zeros(12)), None)
    assert e is not None and e.speed_var > 0.0
    assert e.speed_var == pytest.approx(float(est.kf.P[0, 1, 1]), rel=1e-12)
    assert e.speed_var == pytest.approx(float(e.velocity_cov[0, 0]), rel=1e-6)  # level: body x = odom x
    body = BodyState(t_ns=10 * MS, position=np.zeros(3), quaternion=np.array([1.0, 0, 0, 0]),
                     linear_velocity=np.zeros(3), angular_velocity=np.zeros(3))
    assert truth_estimate(e, body).speed_var == 0.0


def test_a_cycle_read_through_sliding_feet_is_learned_less_and_more_cycles_do_not_undo_it(lib):
    """The same residual, seen through a std at the floor and through one well above it: the doubted gait's
    learned speed stays nearer its label, and eight cycles of it still do (the doubt does not average out)."""
    z = np.array([0.5, 0.5])
    i = 40
    resid = np.array([0.0, 0.04])
    on = dict(slip_gain=2.0, slip_floor=0.022)
    sure, doubted, old = _fresh(lib, **on), _fresh(lib, **on), _fresh(lib, slip_gain=0.0)
    for a, std in ((sure, 0.022), (doubted, 0.04), (old, 0.04)):
        for _ in range(8):
            a.observe(i, z, a.labels[i] + resid, speed_std=std)
    learned = {k: float(a.predicted()[i, 1] - a.labels[i, 1]) for k, a in
               (("sure", sure), ("doubted", doubted), ("old", old))}
    assert learned["sure"] == learned["old"]  # at the floor, or with the gain 0 (off): as before
    assert learned["doubted"] < 0.8 * learned["sure"], learned
    assert doubted.slip_doubt(0.04) == pytest.approx(2.0 * 0.018 / 0.6, rel=1e-12)
    assert doubted.slip_doubt(float("nan")) == 0.0 and old.slip_doubt(1.0) == 0.0
    assert AdaptConfig().slip_gain == 0.0  # off by default: it did not hold out (decision 0030)


def test_with_slip_cost_of_two_gaits_that_explain_a_command_alike_the_one_read_surely_is_chosen(lib):
    a = _fresh(lib, slip_gain=2.0, slip_noise=0.0, slip_cost=1.0)
    z = a.labels[40].copy()
    # gait 40 is the command's own label; teach it that it walks as labelled, but through sliding feet
    for _ in range(3):
        a.observe(40, z, a.labels[40], speed_std=0.06)
    b = _fresh(lib)  # off, the default
    for _ in range(3):
        b.observe(40, z, b.labels[40], speed_std=0.06)
    assert b.choose(z, None, 0.1).index == 40  # without the cost: the gait on the command
    assert a.choose(z, None, 0.1).index != 40
    assert a.gp.doubt[40] == pytest.approx(2.0 * 0.038 / 0.6, rel=1e-9)


def test_the_doubt_is_saved_read_back_and_a_bad_one_refused(lib, tmp_path):
    a = _fresh(lib, slip_gain=2.0)
    z = np.array([0.5, 0.5])
    a.observe(40, z, a.labels[40] + 0.02, speed_std=0.05)
    a.observe(41, z, a.labels[41], speed_std=0.01)
    a.save(tmp_path / "f.json")
    doc = json.loads((tmp_path / "f.json").read_text())
    assert doc["format_version"] == 5  # a doubt is written: the format that holds it
    by = {o["primitive"]: o for o in doc["observations"]}
    assert by[lib.primitives[40].id]["doubt2"] == pytest.approx((2.0 * 0.028) ** 2, rel=1e-9)
    assert "doubt2" not in by[lib.primitives[41].id]  # no doubt: not written
    b = _fresh(lib, slip_gain=2.0)
    b.load(tmp_path / "f.json")
    np.testing.assert_allclose(b.gp.doubt2, a.gp.doubt2, rtol=1e-12)
    np.testing.assert_allclose(b.predicted(), a.predicted(), atol=1e-12)
    body = {k: v for k, v in doc.items() if k != "sha256"}
    for bad in (-1.0, "x", True, 1e9):
        body["observations"] = [{**o, "doubt2": bad} for o in doc["observations"]][:1]
        (tmp_path / "bad.json").write_text(json.dumps({**body, "sha256": _digest(body)}))
        with pytest.raises(UserError, match=r"observations\[0\]\.doubt2"):
            _fresh(lib).load(tmp_path / "bad.json")


def test_a_file_with_doubts_loaded_with_the_doubt_off_learns_as_before_and_keeps_them(lib, tmp_path):
    """Off (`slip_gain` 0) is the choices of before, bit for bit, also after loading a file a doubting run
    saved: its doubts are kept (saved again, format 5) but not read into the speed noise (they were, through
    `slip_noise`, whose default is 1, so a run with the doubt off predicted otherwise than before 0030)."""
    a = _fresh(lib, slip_gain=2.0)
    z = np.array([0.5, 0.5])
    for _ in range(3):
        a.observe(40, z, a.labels[40] + 0.03, speed_std=0.08)
    a.save(tmp_path / "doubted.json")
    doc = json.loads((tmp_path / "doubted.json").read_text())
    body = {k: v for k, v in doc.items() if k != "sha256"}
    body["observations"] = [{k: v for k, v in o.items() if k != "doubt2"} for o in body["observations"]]
    body["format_version"] = 4
    (tmp_path / "plain.json").write_text(json.dumps({**body, "sha256": _digest(body)}))
    off_doubted, off_plain = _fresh(lib), _fresh(lib)
    off_doubted.load(tmp_path / "doubted.json")
    off_plain.load(tmp_path / "plain.json")
    assert off_doubted.gp.doubt2[40] > 0.0
    np.testing.assert_array_equal(off_doubted.predicted(), off_plain.predicted())
    off_doubted.save(tmp_path / "again.json")
    assert json.loads((tmp_path / "again.json").read_text())["format_version"] == 5  # nothing lost


def test_a_cycle_read_with_an_enormous_std_is_saved_in_a_file_that_reads_back(lib, tmp_path):
    """A cycle whose speed std was metres per second (a filter without its feet) gave a doubt whose square
    no longer fitted the file's own check (at most MAX_RESIDUAL^2 a cycle): the run saved a file it then
    refused to read. The doubt is capped there."""
    a = _fresh(lib, slip_gain=2.0)
    for i in range(40, 47):  # at the cap: the file in m/s, read back within its rounding
        a.observe(i, np.array([0.5, 0.5]), a.labels[i], speed_std=50.0)
    a.save(tmp_path / "f.json")
    b = _fresh(lib, slip_gain=2.0)
    b.load(tmp_path / "f.json")
    np.testing.assert_allclose(b.gp.doubt2, a.gp.doubt2, rtol=1e-12)
