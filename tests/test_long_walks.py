"""benchmarks/study_long_walks.py (docs/decisions/0024): the gait the payload robot's closed loop fell on
is one its labels call safe because they come from 10 s walks; walked longer from rest it falls on that
robot and not on the nominal one. Real MuJoCo rollouts of one gait, about 3 s in all."""

from __future__ import annotations

from pathlib import Path

import pytest
from script_support import load_script

from dyretkit.lab.scenario import load_scenario, loopback_bus
from dyretkit.library.loader import load_library
from dyretkit.runtime import RuntimeConfig
from dyretkit.runtime.runtime import Runtime

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / "primitives" / "dyret-default" / "3.0.0"


@pytest.fixture(scope="module")
def study():
    return load_script("benchmarks/study_long_walks.py")


@pytest.fixture(scope="module")
def lib():
    return load_library(LIB)


def test_the_payload_robots_falling_gait_stands_for_its_label_walk_and_falls_in_a_longer_one(study, lib):
    payload = load_scenario("payload")
    assert "p0066" not in study.table_fallers(lib, payload)  # the labels: it never falls
    assert study.long_walk_fallers(lib, payload, 10.0, ids=["p0066"]) == []  # what they walked
    assert study.long_walk_fallers(lib, payload, study.SECONDS, ids=["p0066"]) == ["p0066"]
    assert study.long_walk_fallers(lib, load_scenario("nominal"), study.SECONDS, ids=["p0066"]) == []


def test_avoided_from_start_marks_the_gaits_only_inside_the_block(study, lib):
    index = [p.id for p in lib.primitives].index("p0066")

    def avoided() -> bool:
        rt = Runtime(lib, loopback_bus(None), RuntimeConfig(closed_loop=True))
        assert rt.tip_guard is not None
        return bool(rt.tip_guard.avoid[index]) and bool(rt.selector.avoid is rt.tip_guard.avoid)

    assert not avoided()
    with study.avoided_from_start(["p0066"]):
        assert avoided()
    assert not avoided()


def test_a_bad_scenario_is_one_line_and_exit_2(study, capsys):
    assert study.main(["--scenarios", "no-such-robot"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and len(err.splitlines()) == 1


def test_avoid_without_gaits_or_command_is_one_line_and_exit_2(study, capsys):
    for argv in (["avoid"], ["avoid", "p0066"], ["avoid", ",", "bench", "adaptation"]):
        assert study.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("error: avoid:") and len(err.splitlines()) == 1
