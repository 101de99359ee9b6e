"""The scripted demo on the SHIPPED library (primitives/dyret-default, newest version): straight, left,
right, faster, stop in loopback without a fall, tracking the commands; the closed loop beats open-loop
selection. Fails when no library is shipped: shipping one is part of the project."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.cli import main
from dyretkit.lab.compare import compare, comparison_scripts, score
from dyretkit.library.loader import load_library
from dyretkit.runtime import RuntimeConfig
from dyretkit.runtime.report import SEGMENT_KEYS
from dyretkit.runtime.runtime import play
from dyretkit.runtime.script import load_script

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "primitives" / "dyret-default"


@pytest.fixture(scope="module")
def runs():
    if not SHIPPED.exists():
        pytest.fail(f"no shipped library at {SHIPPED}: the project must ship one (dyret export)")
    lib = load_library(SHIPPED)
    script = load_script(ROOT / "sim" / "scripts" / "demo.yaml")
    return {cl: play(lib, LoopbackBus(), script, RuntimeConfig(closed_loop=cl)) for cl in (False, True)}


def test_dyret_run_json_on_the_default_library(runs, capsys, monkeypatch):
    """The command as a user types it (default library, demo script) gives the same run as the API."""
    monkeypatch.chdir(ROOT)
    assert main(["run", "--script", "sim/scripts/demo.yaml", "--json", "--quiet"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["falls"] == runs[False]["falls"]
    for got, api in zip(doc["segments"], runs[False]["segments"], strict=True):
        for k in SEGMENT_KEYS:
            assert got[k] == pytest.approx(api[k], abs=1e-12)  # lockstep runs are deterministic


@pytest.mark.parametrize("closed", [False, True])
def test_demo_on_shipped_library_walks_without_a_fall_and_tracks(runs, closed):
    rep = runs[closed]
    assert rep["falls"] == 0
    segs = {s["label"]: s for s in rep["segments"]}
    assert list(segs) == ["straight", "left", "right", "faster", "stop"]
    for s in segs.values():
        assert abs(s["achieved_speed"] - s["commanded_speed"]) < 0.04, s
        assert abs(s["achieved_turn_rate"] - s["commanded_turn_rate"]) < 0.15, s
    assert segs["left"]["achieved_turn_rate"] > 0.1 > -0.1 > segs["right"]["achieved_turn_rate"]
    assert segs["faster"]["achieved_speed"] > segs["straight"]["achieved_speed"]
    assert rep["final_state"] == "standing"


def test_closed_loop_beats_open_loop_on_the_demo(runs):
    assert score(runs[True]) < score(runs[False]), (score(runs[True]), score(runs[False]))


@pytest.fixture(scope="module")
def comparison(runs):
    lib = load_library(SHIPPED)
    return compare(lib, comparison_scripts()[1:])  # the demo itself is `runs`


def test_closed_loop_beats_open_loop_on_average_over_other_timelines(comparison):
    """Not every run: a correction needs ~5 s (two settled cycles to measure, then a 1.5 s fade), and
    a command that ends during its transient scores worse than no correction (docs/runtime.md). So
    beyond the demo the claim tested is the mean over the demo's commands held 6-12 s and three random
    timelines, and that the closed loop wins the majority of those runs."""
    assert len(comparison) == 9 and all(r["falls"] == 0 for r in comparison)
    opened = [r["open"] for r in comparison]
    closed = [r["closed"] for r in comparison]
    assert sum(closed) < sum(opened), (opened, closed)
    assert sum(c < o for c, o in zip(closed, opened, strict=True)) > len(comparison) / 2, (opened, closed)


def test_compare_refuses_a_missing_library_in_one_line(capsys, tmp_path):
    from dyretkit.lab.compare import main as compare_main

    assert compare_main(["--library", str(tmp_path / "nothing")]) == 2
    assert "nothing" in capsys.readouterr().err
