"""Robust evaluation: per-row scenarios, labels over seeded scenarios, and their independence of how a batch is
split, chunked or spread over workers."""

import dataclasses

import numpy as np
import pytest

from dyretkit.errors import UserError
from dyretkit.evaluate import EvalConfig, EvalResult, Evaluator, evaluate_params
from dyretkit.evaluate.robust import (
    aggregate,
    evaluate_genomes,
    evaluate_robust,
    penalised,
    scenarios_of,
    spread_cells,
    unpenalised,
)
from dyretkit.gait import builtin_layout
from dyretkit.robot.variation import Variation

SHORT = EvalConfig(duration_s=3.0)
ROBUST = dataclasses.replace(SHORT, scenarios=3, scenario_seed=7)


def _params(n=6, layout="medium", seed=3):
    lay = builtin_layout(layout)
    return lay.params(np.random.default_rng(seed).random((n, lay.size)))


def _same(a, b):
    for f in dataclasses.fields(a):
        assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


def test_no_variations_and_nominal_variations_are_todays_evaluation():
    p = _params(3)
    base = evaluate_params(p, SHORT)
    _same(evaluate_params(p, SHORT, [Variation()] * 3), base)
    _same(evaluate_genomes(p, SHORT), base)  # one scenario: the paper's evaluation, bit-identical
    assert np.array_equal(base.scenarios, [1, 1, 1]) and not base.speed_std.any()


def test_a_row_with_a_variation_is_evaluated_as_if_alone():
    p = _params(3)
    vs = [Variation(), Variation(friction=0.5, latency_s=0.03), Variation(start_noise_rad=1e-3, seed=5)]
    both = evaluate_params(p, SHORT, vs)
    for i in range(3):
        _same(evaluate_params(p[i:i + 1], SHORT, vs[i:i + 1]), _row(both, i))
    assert both.speed[1] != evaluate_params(p[1:2], SHORT).speed[0]


def _row(res, i):
    return type(res)(**{f.name: getattr(res, f.name)[i:i + 1] for f in dataclasses.fields(res)})


def test_scenarios_come_from_the_genome_and_the_run_seed_only():
    p = _params(2)
    a = scenarios_of(p[0], ROBUST, range(3))
    assert a == scenarios_of(p[0].copy(), ROBUST, range(3))
    assert scenarios_of(p[0], ROBUST, [2]) == a[2:]  # scenario i is the same whichever others are asked for
    assert a != scenarios_of(p[1], ROBUST, range(3))
    assert a != scenarios_of(p[0], dataclasses.replace(ROBUST, scenario_seed=8), range(3))
    assert len({v.seed for v in a}) == 3 and all(0.7 <= v.friction <= 1.3 for v in a)


def test_robust_labels_do_not_depend_on_batch_chunking_or_workers():
    p = _params(5)
    whole = evaluate_robust(p, ROBUST)
    _same(EvalResult.concat([evaluate_robust(p[:2], ROBUST), evaluate_robust(p[2:], ROBUST)]), whole)
    _same(evaluate_robust(p, dataclasses.replace(ROBUST, chunk_s=0.37)), whole)
    with Evaluator(ROBUST, workers=2) as ev:
        _same(ev.evaluate(p), whole)
    assert np.all(whole.scenarios == 3)


def test_one_fall_condemns_and_the_verdict_reads_nothing_after_it():
    cfg = dataclasses.replace(ROBUST, duration_s=2.0, sample_hz=10.0, chunk_s=0.5)
    S, k = 20, 3
    samples = np.zeros((2 * k, S, 28))
    samples[..., 2] = 0.46  # upright chassis height
    samples[..., 3] = 1.0  # identity quaternion
    samples[..., 13:25] = 0.2  # knees high
    fall_at = np.full(2 * k, S)
    fall_at[1] = 7  # genome 0: one scenario falls at sample 7
    samples[1, 7:, 2] = 0.0
    samples[2, 12:] = 0.0  # ... another was dropped after the verdict: never simulated, never read
    steps = np.full(2 * k, 10)
    r = aggregate(samples, steps, fall_at, cfg, 2, k)
    assert r.fallen.tolist() == [True, False]
    assert r.time_upright[0] == pytest.approx(0.7) and r.time_upright[1] == 2.0
    assert r.fall_rate.tolist() == [pytest.approx(1 / 3), 0.0] and r.normalized_fitness[0] == 0.0
    # a tolerated fall: the same genome stays up when one in three may fall
    tolerant = aggregate(samples, steps, fall_at, dataclasses.replace(cfg, fall_rate_max=0.34), 2, k)
    assert tolerant.fallen.tolist() == [False, False] and tolerant.fall_rate[0] == pytest.approx(1 / 3)


def test_spread_is_penalised_and_reported():
    p = _params(4)
    plain = evaluate_robust(p, ROBUST)
    pen = evaluate_robust(p, dataclasses.replace(ROBUST, spread_penalty=1.0))
    ok = ~plain.fallen
    assert ok.any() and np.all(plain.speed_std[ok] > 0)
    assert np.all(pen.normalized_fitness[ok] <= plain.normalized_fitness[ok])
    assert np.array_equal(pen.speed, plain.speed)


def test_the_subtract_rule_is_the_first_robust_fitness_and_reaches_zero():
    cfg = dataclasses.replace(ROBUST, spread_penalty=0.5)
    stab = np.array([0.0, 0.3, 0.8, 0.8, 1.0])
    spread = np.array([0.0, 0.2, 0.4, 3.0, 0.0])
    assert np.allclose(penalised(stab, spread, cfg), np.maximum(stab - 0.5 * spread, 0.0))
    assert penalised(stab, spread, cfg)[3] == 0.0
    # the screen compares with the label before its spread was paid for
    assert np.allclose(unpenalised(penalised(stab[:3], spread[:3], cfg), spread[:3], cfg), stab[:3])


def test_the_divide_rule_never_loses_the_ordering_by_spread():
    cfg = dataclasses.replace(ROBUST, spread_penalty=1.0, spread_rule="divide")
    spread = np.array([0.0, 0.5, 1.0, 3.0, 10.0, 100.0])
    for s in (0.0, 0.5, 1.0):
        v = penalised(np.full(6, s), spread, cfg)
        assert np.all(v > 0) and np.all(np.diff(v) < 0)  # every spread distinguishable, however large
        assert np.allclose(unpenalised(v, spread, cfg), (1 + s) / 2)
    # stability breaks ties between equally held labels; at penalty 1 it is worth at most a cell of spread
    assert penalised(np.array([1.0]), np.array([1.01]), cfg)[0] < penalised(np.array([0.0]), np.array([0.0]), cfg)[0]
    assert penalised(np.array([0.9]), np.array([0.5]), cfg)[0] > penalised(np.array([0.1]), np.array([0.5]), cfg)[0]


def test_divide_rule_labels_keep_a_positive_fitness_where_subtract_gives_zero():
    p = _params(4)
    sub = evaluate_robust(p, dataclasses.replace(ROBUST, spread_penalty=50.0))
    div = evaluate_robust(p, dataclasses.replace(ROBUST, spread_penalty=50.0, spread_rule="divide"))
    ok = ~sub.fallen
    assert ok.any() and np.all(sub.normalized_fitness[ok] == 0.0)
    assert np.all(div.normalized_fitness[ok] > 0.0)
    spread = spread_cells(div.speed_std, div.turn_rate_std, ROBUST)
    assert np.all(div.normalized_fitness[ok] <= 1.0 / (1 + 50.0 * spread[ok]))
    assert np.array_equal(div.speed, sub.speed) and np.array_equal(div.fallen, sub.fallen)


@pytest.mark.parametrize("doc, msg", [
    ({"scenarios": 0}, "scenarios: expected an integer in [1, 64], got 0"),
    ({"scenarios": 2.5}, "expected an integer"),
    ({"friction_min": 1.5, "friction_max": 1.2}, "friction_min/friction_max"),
    ({"latency_max_s": 1.0}, "latency_max_s: expected a finite number in [0, 0.2], got 1.0"),
    ({"fall_rate_max": 1.0}, "fall_rate_max: expected a finite number in [0, 1), got 1.0"),
    ({"spread_rule": "multiply"}, "unknown spread rule 'multiply' (known: subtract, divide)"),
])
def test_bad_robust_settings_are_one_line(doc, msg):
    with pytest.raises(UserError) as e:
        EvalConfig.from_dict(doc)
    assert msg in str(e.value) and "\n" not in str(e.value)


def test_label_scenarios_keep_nominal_physics_and_alone_give_the_descriptors():
    cfg = dataclasses.replace(SHORT, scenarios=4, label_scenarios=2, scenario_seed=7)
    p = _params(4, layout="simple")
    for g in p:
        vs = scenarios_of(g, cfg, range(4))
        assert all(Variation(start_noise_rad=v.start_noise_rad, seed=v.seed) == v for v in vs[:2])
        assert not any(Variation(start_noise_rad=v.start_noise_rad, seed=v.seed) == v for v in vs[2:])
        # the draws of the perturbed scenarios do not depend on how many are label scenarios
        assert vs[2:] == scenarios_of(g, dataclasses.replace(cfg, label_scenarios=0), range(2, 4))
    res = evaluate_robust(p, cfg)
    rows = np.repeat(p, 4, axis=0)
    per = evaluate_params(rows, cfg, [v for g in p for v in scenarios_of(g, cfg, range(4))])
    for i in range(len(p)):
        if res.fallen[i]:
            continue
        sl = slice(4 * i, 4 * i + 2)
        assert res.speed[i] == np.median(per.speed[sl]) and res.turn_rate[i] == np.median(per.turn_rate[sl])
        assert res.speed_std[i] == np.std(per.speed[4 * i:4 * i + 4])  # the spread is over all four
    assert (~res.fallen).any()


def test_label_scenarios_cannot_exceed_the_scenarios():
    with pytest.raises(UserError, match="label_scenarios: must lie in \\[0, scenarios = 2\\]"):
        EvalConfig.from_dict({"scenarios": 2, "label_scenarios": 3})
