"""`dyret bench reach`: the command-space map and the corrected repertoire, on the shipped 3.0.0 (short holds,
a 2 x 2 grid) and on small libraries built from its gaits."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os

import numpy as np
import pytest

from dyretkit.cli import main
from dyretkit.lab.reach import (
    TOLERANCE,
    command_grid,
    command_order,
    corrected_qd,
    default_span,
    draw_map,
    inside_reach,
    measured_settle_s,
    reach_benchmark,
)
from dyretkit.library.loader import load_library
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.resources import resource_dir

LIB = resource_dir("primitives") / "dyret-default" / "3.0.0"


@pytest.fixture(scope="module")
def lib():
    return load_library(LIB)


def _one_line_exit_2(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def test_the_default_span_is_what_the_labels_reach_on_both_sides_rounded_down(lib):
    # 3.0.0's labels reach -0.236..0.247 m/s and -0.868..0.874 rad/s: issue 27's +-0.2 x +-0.8
    assert default_span(lib) == (0.2, 0.8)
    g = command_grid((0.2, 0.8), (3, 2))
    assert g.tolist() == [[-0.2, -0.8], [-0.2, 0.0], [-0.2, 0.8], [0.2, -0.8], [0.2, 0.0], [0.2, 0.8]]


def test_a_hold_is_measured_over_whole_gait_cycles():
    assert measured_settle_s(12.0, 1.0, 2.5) == pytest.approx(3.0, abs=1e-5)  # nine whole cycles
    assert measured_settle_s(2.0, 1.0, 2.5) == pytest.approx(1.0, abs=1e-5)  # at least one


def test_json_fields_and_png_of_a_2x2_map(capsys, tmp_path):
    png = tmp_path / "map.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n an older map")  # a figure (a file that is not one is refused)
    assert main(["bench", "reach", str(LIB), "--grid", "2x2", "--hold", "2", "--warmup", "0", "--modes",
                 "open", "--no-qd", "--json", "--png", str(png), "--seed", "3"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["grid"] == [2, 2] and doc["span"] == {"speed": 0.2, "turn_rate": 0.8}
    assert doc["tolerance"] == {"speed": TOLERANCE[0], "turn_rate": TOLERANCE[1]}
    assert len(doc["commands"]) == len(doc["inside"]) == 4
    r = doc["scenarios"]["nominal"]["open"]
    assert sorted(r["order"]) == [0, 1, 2, 3] and r["walked"] == 4 and r["falls"] == 0
    assert r["inside"] == sum(doc["inside"]) and 0 <= r["reached_inside"] <= r["inside"]
    assert r["share_inside"] == (r["reached_inside"] / r["inside"] if r["inside"] else None)
    for (v, w), a, ok in zip(doc["commands"], r["achieved"], r["reached"], strict=True):
        assert abs(a[0]) < 0.4 and abs(a[1]) < 2.0  # the robot's speeds, not garbage
        assert ok == (abs(a[0] - v) <= TOLERANCE[0] and abs(a[1] - w) <= TOLERANCE[1])
    assert "qd" not in doc
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # replaced whole
    assert [p.name for p in tmp_path.iterdir()] == ["map.png"]  # no temp file left beside it


def test_a_command_on_an_open_loop_label_is_reached_and_one_far_outside_is_excluded(lib):
    p = lib.by_id("p0046")  # a straight walk at 0.06 m/s
    far = (0.6, 3.0)  # twice what any gait does
    doc = reach_benchmark(lib, ["nominal"], ("open",), commands=np.array([[p.speed, p.turn_rate], far]),
                          hold_s=6.0, warmup_s=0.0, qd=False)
    assert doc["inside"] == [True, False]
    r = doc["scenarios"]["nominal"]["open"]
    assert r["reached"][0] and not r["fell"][0]
    a = r["achieved"][0]
    assert abs(a[0] - p.speed) <= TOLERANCE[0] and abs(a[1] - p.turn_rate) <= TOLERANCE[1]
    assert not r["reached"][1]
    assert (r["inside"], r["reached_inside"], r["share_inside"]) == (1, 1, 1.0)  # the far one is not counted
    assert r["share_all"] == 0.5


def test_every_label_is_inside_the_reach_and_beyond_the_extremes_is_not(lib):
    labels = np.array([[p.speed, p.turn_rate] for p in lib.primitives])
    assert inside_reach(lib, labels).all()
    beyond = labels[np.argmax(labels[:, 0])] + [0.01, 0.0]  # past the fastest gait
    assert not inside_reach(lib, beyond[None, :])[0]


def test_the_same_seed_gives_the_same_map_and_another_seed_another_order(lib):
    kw = dict(dims=(2, 1), hold_s=2.0, warmup_s=0.0, qd=False)
    a = reach_benchmark(lib, ["nominal"], ("open",), seed=1, **kw)
    b = reach_benchmark(lib, ["nominal"], ("open",), seed=1, **kw)
    for d in (a, b):
        d["scenarios"]["nominal"]["open"].pop("seconds")
    assert a == b
    assert a["scenarios"]["nominal"]["open"]["order"] == command_order(2, 1)
    assert len({tuple(command_order(5, s)) for s in range(4)}) > 1


def test_a_lucky_label_loses_its_cell_in_the_corrected_repertoire(lib):
    """A gait copied under a label in another cell claims two cells; re-evaluated, both copies fall in the
    gait's true cell, and one cell is kept with the re-evaluated fitness."""
    p = lib.by_id("p0046")
    lucky = dataclasses.replace(p, id="lucky", speed=-0.2, turn_rate=0.8, cell=-1)
    small = PrimitiveLibrary("two", "0.0.1", [p, lucky], dict(lib.descriptor_ranges), copy.deepcopy(lib.manifest))
    q = corrected_qd(small, runs=2, seed=0, workers=1)
    assert q["gaits"] == 2 and q["cells"] == 100 and q["coverage"] == 0.02
    assert q["stayed_in_cell"] == 1 and q["fell"] == 0
    assert q["corrected_coverage"] == 0.01
    assert 0.0 < q["corrected_qd_score"] <= 1.0  # one gait's normalised fitness
    assert q["qd_score"] == pytest.approx(2 * p.normalized_fitness)
    assert q == {**corrected_qd(small, runs=2, seed=0, workers=1), "seconds": q["seconds"]}


def test_the_png_is_written_atomically_through_a_temp_file(lib, tmp_path, monkeypatch):
    doc = {"library": {"name": "x", "version": "1"}, "commands": [[0.0, 0.0], [0.1, 0.2]], "inside": [True, False],
           "tolerance": {"speed": 0.03, "turn_rate": 0.1},
           "scenarios": {"nominal": {"open": {"reached": [True, False], "fell": [False, False],
                                               "achieved": [[0.0, 0.01], None], "share_inside": 1.0}}}}
    out = tmp_path / "m.png"
    seen: list[str] = []
    orig = os.replace

    def spy(src, dst, *a, **k):  # the real rename, watched: the final name appears only whole
        seen.append(str(dst))
        assert not out.exists()
        with open(src, "rb") as fh:
            assert fh.read(4) == b"\x89PNG"
        return orig(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", spy)
    draw_map(doc, out, lib)
    monkeypatch.undo()
    assert str(out) in seen and out.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, says", [
    (["--grid", "7by7"], "--grid"),
    (["--grid", "0x3"], "--grid"),
    (["--scenario", "no-such-floor"], "no such scenario"),
    (["--scenarios", "nominal,icy"], "no such scenario"),
    (["--modes", "open,fast"], "--modes"),
    (["--hold", "0.5"], "--hold"),
    (["--span", "0.2"], "--span"),
    (["--no-map", "--no-qd"], "--no-map"),
    (["--scenario", "nominal", "--scenarios", "all"], "give one"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, says):
    assert says in _one_line_exit_2(capsys, ["bench", "reach", str(LIB), *argv])


def test_a_png_that_cannot_be_written_is_refused_before_any_walking(capsys, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    err = _one_line_exit_2(capsys, ["bench", "reach", str(LIB), "--png", str(blocker / "map.png")])
    assert "map.png" in err
    assert blocker.read_text() == "not a directory"


def _tiny(mode: str, seed: int = 0, qd: bool = False) -> dict:
    doc = {"library": {"name": "x", "version": "1", "primitives": 2}, "grid": [1, 1],
           "span": {"speed": 0.1, "turn_rate": 0.1}, "hold_s": 2.0, "warmup_s": 0.0, "seed": seed,
           "tolerance": {"speed": 0.03, "turn_rate": 0.1}, "commands": [[0.0, 0.0]], "inside": [True],
           "reach": "hull", "scenarios": {"nominal": {mode: {
               "reached": [True], "fell": [False], "achieved": [[0.0, 0.0]], "falls": 0, "warmup_falls": 0,
               "walked": 1, "reached_inside": 1, "inside": 1, "share_inside": 1.0, "reached_all": 1,
               "share_all": 1.0, "seconds": 1.0}}}}
    if qd:
        doc["qd"] = {"corrected_coverage": 0.5}
    return doc


def test_maps_from_separate_processes_merge_into_one_and_different_settings_are_refused(tmp_path, capsys):
    from dyretkit.errors import UserError
    from dyretkit.lab.reach import main as reach_main
    from dyretkit.lab.reach import merge

    m = merge([_tiny("adapt"), _tiny("open", qd=True)])
    assert list(m["scenarios"]["nominal"]) == ["open", "adapt"] and m["qd"] == {"corrected_coverage": 0.5}
    with pytest.raises(UserError, match="in two maps"):
        merge([_tiny("open"), _tiny("open")])
    with pytest.raises(UserError, match="seed"):
        merge([_tiny("open"), _tiny("closed", seed=1)])
    a, b, bad = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "bad.json"
    a.write_text(json.dumps(_tiny("open")))
    b.write_text(json.dumps(_tiny("closed")))
    broken = _tiny("adapt")
    del broken["scenarios"]["nominal"]["adapt"]["walked"]
    bad.write_text(json.dumps(broken))
    out = tmp_path / "both.png"
    assert reach_main([str(a), str(b), "--png", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG" and "| nominal | closed |" in capsys.readouterr().out
    assert reach_main([str(a), str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "map 2" in err


# -- the second share: the hull of the scenario's matching condition (issue 27's per-condition table) -------
def _with_table(lib, **scale) -> PrimitiveLibrary:
    """`lib` with a made-up condition table (no simulation): condition name -> (speed x, turn rate x) of
    every label, the first gait fallen in every run of each (no label: NaN)."""
    from dyretkit.library.primitive import ConditionLabel

    def label(k: int, p, s: tuple[float, float]) -> ConditionLabel:
        v, w = (math.nan, math.nan) if k == 0 else (p.speed * s[0], p.turn_rate * s[1])
        return ConditionLabel(speed=v, turn_rate=w, speed_std=0.0, turn_rate_std=0.0, fall_rate=float(k == 0), runs=1)

    return dataclasses.replace(lib, primitives=[
        dataclasses.replace(p, conditions={n: label(k, p, s) for n, s in scale.items()})
        for k, p in enumerate(lib.primitives)])


def test_the_condition_hull_is_the_matching_conditions_labels_and_none_without_a_match(lib):
    from dyretkit.lab.reach import condition_reach

    made = _with_table(lib, **{"low-friction": (0.5, 1.0), "nominal": (1.0, 1.0)})
    fast = [0.15, 0.0]  # inside the labels' reach (0.247 m/s), beyond the slowed condition's (0.124)
    slow = [0.05, 0.0]
    assert inside_reach(made, np.array([fast, slow])).tolist() == [True, True]
    name, ins = condition_reach(made, "low-friction", np.array([fast, slow]))
    assert name == "low-friction" and ins is not None and ins.tolist() == [False, True]
    labels = np.array([[p.speed, p.turn_rate] for p in made.primitives[1:]])  # the fallen gait spans nothing
    _, on = condition_reach(made, "nominal", labels)
    assert on is not None and on.all()
    assert not condition_reach(made, "nominal", np.array([[made.primitives[0].speed + 1.0, 0.0]]))[1].any()
    assert condition_reach(made, "weak-knee", np.array([fast])) == (None, None)  # no such condition
    assert condition_reach(lib, "nominal", np.array([fast])) == (None, None)  # no table at all


def test_the_map_reports_the_condition_hull_share_beside_the_headline(lib):
    from dyretkit.lab.reach import format_text, merge

    made = _with_table(lib, **{"low-friction": (0.5, 1.0)})
    fast, slow = [0.15, 0.0], [0.05, 0.0]
    doc = reach_benchmark(made, ["low-friction", "nominal"], ("open",), commands=np.array([fast, slow]),
                          hold_s=2.0, warmup_s=0.0, qd=False)
    assert doc["condition_reach"] == {"low-friction": {"condition": "low-friction", "inside": [False, True]},
                                      "nominal": {"condition": None, "inside": None}}
    r = doc["scenarios"]["low-friction"]["open"]
    c = r["condition_hull"]
    assert c["condition"] == "low-friction" and c["inside"] == 1
    assert c["reached_inside"] == int(r["reached"][1])  # the slow command only
    assert c["share_inside"] == c["reached_inside"] / 1
    assert (r["inside"], r["reached_inside"]) == (2, sum(r["reached"]))  # the headline: the nominal labels' hull
    assert doc["scenarios"]["nominal"]["open"]["condition_hull"] is None
    text = format_text(doc)
    assert "| condition hull |" in text
    assert f"| {c['reached_inside']}/1 ({100 * c['share_inside']:.0f} %, low-friction) |" in text
    assert "| nominal | open |" in text and text.count(" | - | ") >= 1
    # merged from separate processes it stays; two maps that disagree on it are refused
    one = {**doc, "scenarios": {"low-friction": doc["scenarios"]["low-friction"]}}
    two = {**doc, "scenarios": {"nominal": doc["scenarios"]["nominal"]}}
    assert merge([one, two])["condition_reach"] == doc["condition_reach"]
    other = copy.deepcopy(two)
    other["condition_reach"]["low-friction"]["inside"] = [True, True]
    from dyretkit.errors import UserError

    with pytest.raises(UserError, match="condition hull differs"):
        merge([one, other])
