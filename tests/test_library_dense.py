"""dyret-default 4.0.0, the dense library of issue 27 (docs/decisions/0020-dense-library-per-condition-labels.md):
the run's 20 x 20 grid, every gait with its condition table, within its servos' no-load speed and certified not
to fall under the default suite. It ships beside 3.0.0, which stays the default until issue 27's command-space
map passes. Like tests/test_library_shipped.py these fail, not skip, when it is missing."""

from __future__ import annotations

import hashlib

import numpy as np

from dyretkit.evaluate.speeds import peak_joint_speeds
from dyretkit.library.loader import load_library, primitives_dir
from dyretkit.library.report import resimulate, sample_ids
from dyretkit.library.robustness import load_suite, run_suite, suites_dir
from dyretkit.robot import load_meta

DENSE = primitives_dir() / "dyret-default" / "4.0.0"


def test_the_dense_library_has_a_full_condition_table_for_at_least_250_gaits():
    lib = load_library(DENSE)
    assert lib.grid_dims == (20, 20) and len(lib.primitives) >= 250
    suite = load_suite("conditions")
    assert lib.condition_names() == tuple(c.name for c in suite.conditions)
    sec = lib.manifest["conditions"]
    assert sec["suite"] == "conditions"
    assert sec["suite_sha256"] == hashlib.sha256((suites_dir() / "conditions.yaml").read_bytes()).hexdigest()
    runs = {c.name: len(c.variations) for c in suite.conditions}
    for p in lib.primitives:
        assert p.conditions is not None and {k: v.runs for k, v in p.conditions.items()} == runs
    sel = lib.manifest["selection"]
    assert sel["excluded_overspeed"] >= 0  # exported with --within-servo-speed
    assert (sel["certification_suite"], sel["certification_rule"]) == ("default", "upright")
    cmd = lib.manifest["provenance"]["commands"][-1]
    assert "--within-servo-speed" in cmd and "--conditions conditions" in cmd and "--certify default" in cmd


def test_a_sample_of_dense_gaits_stays_within_its_servos_no_load_speed():
    lib = load_library(DENSE)
    prims = [lib.by_id(i) for i in sample_ids(lib, 12)]  # export checked all of them; 12 rollouts here
    peak = peak_joint_speeds(np.stack([p.params for p in prims]))
    assert (peak <= load_meta().velocity_limit[None, :]).all()


def test_a_few_dense_gaits_resimulate_exactly_with_their_condition_table():
    lib = load_library(DENSE)
    r = resimulate(lib, 3, workers=2)
    assert not r.fell
    assert {k for k in r.max_dev if k.startswith("conditions.")} == {
        "conditions.speed", "conditions.turn_rate", "conditions.speed_std", "conditions.turn_rate_std",
        "conditions.fall_rate", "conditions.runs"}
    assert all(v <= 1e-9 for v in r.max_dev.values()), r.max_dev


def test_a_few_dense_gaits_never_fall_under_the_default_suite():
    report = run_suite(load_library(DENSE), load_suite("default"), workers=2, limit=3)
    assert all(c.fell == 0.0 for c in report.conditions)
