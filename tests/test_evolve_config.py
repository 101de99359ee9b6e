"""Experiment configs: the paper's six at Table 1's settings, overrides, and one-line errors for bad files."""

from fractions import Fraction

import pytest

from dyretkit.errors import UserError
from dyretkit.evolve import CONFIG_NAMES, load_config
from dyretkit.evolve.config import PAPER_CONFIGS

BASE = """
name: t
evals: 100
init: 10
batch: 10
stages:
  - {layout: simple, until: "1/2"}
  - {layout: complex}
"""


def _write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", PAPER_CONFIGS)
def test_paper_configs_use_table_1_settings(name):
    cfg = load_config(name)
    assert (cfg.evals, cfg.init, cfg.batch, cfg.sigma, cfg.probability) == (30_000, 1_000, 100, 0.2, 1.0)
    assert cfg.dims == (20, 20) and cfg.eval.duration_s == 10.0
    assert cfg.evals // cfg.batch == 300


def test_paper_stage_schedules():
    assert [s.layout for s in load_config("incremental").stages] == ["simple", "medium", "complex"]
    assert load_config("incremental").stage_ends() == [10_000, 20_000, 30_000]
    assert load_config("incremental2").stage_ends() == [15_000, 30_000]
    assert [s.layout for s in load_config("incremental3").stages] == ["simple", "complex"]
    assert [s.layout for s in load_config("complex").stages] == ["complex"]


def test_quick_is_a_named_config_and_overrides_scale_the_stages():
    assert "quick" in CONFIG_NAMES
    cfg = load_config("incremental", evals=3000, init=200, seed=7)
    assert (cfg.evals, cfg.init, cfg.seed) == (3000, 200, 7)
    assert cfg.stage_ends() == [1000, 2000, 3000]


def test_resolved_config_round_trips(tmp_path):
    import yaml

    from dyretkit.evolve.config import config_from_dict

    cfg = load_config("incremental", evals=999)
    again = config_from_dict(yaml.safe_load(yaml.safe_dump(cfg.to_dict())), "x")
    assert again.to_dict() == cfg.to_dict()
    assert again.stages[0].until == Fraction(1, 3)


def test_a_key_given_twice_is_refused_in_one_line_naming_it(tmp_path):
    """YAML calls a repeated key an error; PyYAML would keep the last one silently."""
    p = _write(tmp_path, BASE + "\nbatch: 20\n")
    with pytest.raises(UserError) as exc:
        load_config(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg and "'batch' given twice" in msg


@pytest.mark.parametrize("bad, words", [
    ("\nbatchsize: 10\n", ["batchsize", "unknown"]),
    ("\nmutation: {sigma: 0.2, prob: 1}\n", ["mutation", "prob"]),
    ("\nbatch: ten\n", ["batch", "integer"]),
    ("\nmutation: {sigma: -1}\n", ["mutation.sigma"]),
    ("\ngrid: {dims: [20]}\n", ["grid.dims"]),
    ("\neval: {duration_s: fast}\n", ["eval", "duration_s"]),
    ("\nadaptive: {window: 0}\n", ["adaptive", "window"]),
    ("\nsnapshots: [1, -2]\n", ["snapshots"]),
    # integers beyond the double range (YAML reads them exactly; float() and isfinite raise on them)
    (f"\nmutation: {{sigma: 1{'0' * 400}}}\n", ["mutation.sigma", "finite"]),
    (f"\neval: {{duration_s: 1{'0' * 400}}}\n", ["eval.duration_s", "finite"]),
    (f"\ngrid: {{ranges: {{speed: [0, 1{'0' * 400}]}}}}\n", ["grid.ranges.speed", "finite"]),
    ("\nlayouts: {big: {genes: [{param: amplitude, joints: [fl_j0], range: [0, 1" + "0" * 400 + "]}]}}\n",
     ["genes[0]", "finite"]),
])
def test_bad_keys_and_types_are_one_line_errors_naming_file_and_key(tmp_path, bad, words):
    key = bad.strip().split(":")[0]
    base = "\n".join(line for line in BASE.splitlines() if not line.startswith(f"{key}:"))  # not a key twice
    p = _write(tmp_path, base + bad)
    with pytest.raises(UserError) as exc:
        load_config(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg
    for w in words:
        assert w in msg


@pytest.mark.parametrize("stages, words", [
    ('[{layout: simple, until: 0.6}, {layout: medium, until: 0.3}, {layout: complex}]', ["out of order", "stages[1]"]),
    ('[{layout: simple, until: 0.5}, {layout: complex, until: 0.8}]', ["last stage", "stages[1]"]),
    ('[{layout: simple}, {layout: complex}]', ["until", "stages[0]"]),
    ('[{layout: fancy}]', ["unknown layout", "fancy"]),
    ('[{layout: simple, until: 1.5}, {layout: complex}]', ["(0, 1]"]),
    ('[{layout: complex, until: 0.5}, {layout: simple}]', ["does not nest"]),
])
def test_bad_stage_lists_are_rejected(tmp_path, stages, words):
    p = _write(tmp_path, f"evals: 10\nstages: {stages}\n")
    with pytest.raises(UserError) as exc:
        load_config(p)
    for w in words:
        assert w in str(exc.value)


def test_unknown_name_and_bad_yaml(tmp_path):
    with pytest.raises(UserError, match="unknown config 'nope'"):
        load_config("nope")
    with pytest.raises(UserError, match="not valid YAML"):
        load_config(_write(tmp_path, "stages: [\n"))


def test_custom_layout_from_the_config(tmp_path):
    text = """
stages:
  - {layout: simple, until: 0.5}
  - {layout: sides}
layouts:
  sides:
    genes:
      - {param: amplitude, joints: [fl_j0, bl_j0, fr_j0, br_j0], range: [-0.25, 0.25]}
      - {param: amplitude, joints: [fl_j1, bl_j1, fr_j1, br_j1], range: [-0.5, 0.5]}
      - {param: amplitude, joints: [fl_j2, bl_j2, fr_j2, br_j2], range: [-0.35, 0.35]}
      - {param: period, joints: [fl_j0, fl_j1, fl_j2, fr_j0, fr_j1, fr_j2, bl_j0, bl_j1, bl_j2, br_j0, br_j1, br_j2], range: [0.5, 2.0]}
"""
    from dyretkit.robot import load_meta

    legs = load_meta().legs
    if set(legs) != {"fl", "fr", "bl", "br"}:
        pytest.skip("leg names differ")
    cfg = load_config(_write(tmp_path, text))
    assert cfg.layout("sides").size == 4 and cfg.final_layout == "sides"


def test_the_adaptive_study_configs_load_and_differ_only_in_the_schedule():
    """sim/studies/ (docs/adaptive-upgrades.md): same search, three ways to time the upgrades."""
    from pathlib import Path

    studies = Path(__file__).resolve().parents[1] / "sim" / "studies"
    fixed = load_config("incremental", evals=6000, init=500)
    adaptive = load_config(studies / "incremental-adaptive.yaml", evals=6000, init=500)
    early = load_config(studies / "incremental-early.yaml", evals=6000, init=500)
    assert adaptive.adaptive is not None and (adaptive.adaptive.window, adaptive.adaptive.min_improvement) == (5, 0.1)
    assert adaptive.stage_ends() == fixed.stage_ends() == [2000, 4000, 6000]  # adaptive: latest ends
    assert early.adaptive is None and early.stage_ends() == [1500, 2400, 6000]
    for cfg in (adaptive, early):
        assert [s.layout for s in cfg.stages] == [s.layout for s in fixed.stages]
        assert (cfg.batch, cfg.sigma, cfg.probability, cfg.dims) == (fixed.batch, fixed.sigma, fixed.probability,
                                                                       fixed.dims)
        assert cfg.eval == fixed.eval


def test_the_shipped_librarys_run_sees_every_difference_of_the_benchmark_suite():
    from dyretkit.library.robustness import load_suite

    e = load_config("robust").eval
    assert e.robust and e.spread_rule == "divide" and e.label_scenarios >= 2
    ranges = {"friction": (e.friction_min, e.friction_max), "servo_kp": (e.servo_kp_min, e.servo_kp_max),
              "servo_torque": (e.servo_torque_min, e.servo_torque_max),
              "mass_scale": (e.mass_scale_min, e.mass_scale_max), "payload_kg": (0.0, e.payload_max_kg),
              "latency_s": (0.0, e.latency_max_s), "slope_rad": (0.0, e.slope_max_rad)}
    for cond in load_suite("default").conditions:
        for v in cond.variations:
            for name, (lo, hi) in ranges.items():
                assert lo <= getattr(v, name) <= hi, (cond.name, name)
