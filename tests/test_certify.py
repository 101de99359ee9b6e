"""Export-time certification (`dyret export --certify`, library/certify.py): labels from held-out scenarios."""

from __future__ import annotations

import json

import numpy as np
import pytest
from library_support import EVAL, make_run_dir

from dyretkit.cli import main
from dyretkit.errors import UserError
from dyretkit.evaluate.robust import evaluate_robust
from dyretkit.evolve.rundir import load_archive
from dyretkit.library import certify as C
from dyretkit.library.loader import load_library
from dyretkit.library.report import resimulate

PROFILE = """\
name: tiny
eval:
  scenarios: 2
  scenario_seed: 4242
  friction_min: 0.5
  servo_kp_min: 0.6
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_run_dir(tmp_path_factory.mktemp("certify") / "run")


def _profile(tmp_path, text=PROFILE):
    p = tmp_path / "profile.yaml"
    p.write_text(text)
    return p


def test_the_shipped_profile_loads_and_holds_out_its_scenarios():
    prof = C.load_profile("default")
    cfg = C.certification_config(EVAL, prof)
    assert cfg.scenarios >= 8 and cfg.label_scenarios == 0
    assert cfg.scenario_seed != EVAL.scenario_seed
    # at least as wide as the project's suite: friction 0.6, servo gain 0.7, torque 0.8, payload 0.5 kg
    assert cfg.friction_min <= 0.6 and cfg.servo_kp_min <= 0.7 and cfg.servo_torque_min <= 0.8
    assert cfg.payload_max_kg >= 0.5 and cfg.latency_max_s >= 0.02
    # the run's own judging is kept: duration, fall tests
    assert cfg.duration_s == EVAL.duration_s and cfg.tilt_limit_rad == EVAL.tilt_limit_rad


@pytest.mark.parametrize("text, needle", [
    ("eval: {scenarios: 4}\nextra: 1\n", "extra"),
    ("eval: {scenarios: 4, bogus: 2}\n", "bogus"),
    ("eval: {scenarios: 1}\n", "at least 2 scenarios"),
    ("eval: {friction_min: -1, scenarios: 3}\n", "friction_min"),
    ("eval: {}\n", "eval"),
    ("- a list\n", "mapping"),
    ("name: 'bad name!'\neval: {scenarios: 3}\n", "name"),
])
def test_bad_profiles_are_refused_in_one_line(tmp_path, text, needle):
    with pytest.raises(UserError) as e:
        C.load_profile(str(_profile(tmp_path, text)))
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and "profile.yaml" in msg


def test_unknown_profile_names_the_known_ones(tmp_path):
    with pytest.raises(UserError, match="known: default"):
        C.load_profile("no-such-profile")
    with pytest.raises(UserError, match="not found"):
        C.load_profile(str(tmp_path / "missing.yaml"))


def test_cells_clip_to_the_grid_and_one_gait_stays_per_cell():
    dims, ranges = [20, 20], {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}
    cells = C.cells_of(np.array([-1.0, 0.99, 5.0, -0.05]), np.array([-0.3, 0.29, -9.0, 0.0]), dims, ranges)
    assert cells.tolist() == [0, 19 * 20 + 19, 19 * 20 + 0, 9 * 20 + 10]
    keep = C.one_per_cell(np.array([3, 5, 3, 3, 5]), np.array([1.0, 2.0, 4.0, 4.0, 1.0]))
    assert keep.tolist() == [1, 2]  # cell 3: the fittest, the first of a tie; cell 5: the fittest


def test_certified_export_relabels_from_the_held_out_scenarios(tmp_path, run_dir):
    prof = _profile(tmp_path)
    out = tmp_path / "libs"
    assert main(["export", str(run_dir), "--name", "lab", "--version", "1.0.0", "--out", str(out),
                 "--certify", str(prof), "--workers", "1"]) == 0
    lib = load_library(out / "lab" / "1.0.0")
    cfg = lib.evaluation_config()
    assert (cfg.scenarios, cfg.scenario_seed, cfg.friction_min, cfg.label_scenarios) == (2, 4242, 0.5, 0)
    params = np.stack([p.params for p in lib.primitives])
    direct = evaluate_robust(params, cfg)
    labels = np.array([[p.turn_rate, p.speed] for p in lib.primitives])
    np.testing.assert_array_equal(labels, np.c_[direct.turn_rate, direct.speed])
    assert not direct.fallen.any()
    assert all(p.spread is not None and p.spread.scenarios == 2 and p.spread.fall_rate == 0.0
               for p in lib.primitives)
    # each primitive sits in the cell of its certified label, one per cell
    cells = C.cells_of(labels[:, 0], labels[:, 1], [20, 20], {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)})
    assert [p.cell for p in lib.primitives] == sorted(cells.tolist())
    assert len(set(cells.tolist())) == len(cells)
    sel = json.loads((out / "lab" / "1.0.0" / "manifest.json").read_text())["selection"]
    assert sel["certification_profile"] == "tiny" and sel["certification_scenarios"] == 2
    assert sel["exported"] == len(lib.primitives)
    assert sel["certified_candidates"] >= sel["exported"] + sel["excluded_same_cell"]
    assert "--certify" in lib.manifest["provenance"]["export"]["command_line"]
    # the archive's labels are not what shipped: the held-out scenarios moved them
    snap = load_archive(run_dir / "archive.npz")
    moved = 0
    for p in lib.primitives:
        i = int(np.flatnonzero(np.all(snap.params == p.params, axis=(1, 2)))[0])
        moved += (snap.turn_rate[i], snap.speed[i]) != (p.turn_rate, p.speed)
    assert moved == len(lib.primitives)
    # and `validate --resimulate` reproduces them: the library names the settings they came from
    res = resimulate(lib, n=len(lib.primitives))
    assert max(res.max_dev.values()) == 0.0


def test_max_spread_applies_to_the_certified_spread(tmp_path, run_dir):
    prof = _profile(tmp_path)
    out = tmp_path / "libs"
    assert main(["export", str(run_dir), "--name", "all", "--version", "1.0.0", "--out", str(out),
                 "--certify", str(prof)]) == 0
    assert main(["export", str(run_dir), "--name", "tight", "--version", "1.0.0", "--out", str(out),
                 "--certify", str(prof), "--max-spread", "0.3"]) == 0
    every, tight = load_library(out / "all" / "1.0.0"), load_library(out / "tight" / "1.0.0")
    worst = max(max(p.spread.speed_std / 0.03, p.spread.turn_rate_std / 0.1) for p in every.primitives)
    assert worst > 0.3, "the fixture must hold a gait the tight filter drops"
    assert len(tight.primitives) < len(every.primitives)
    for p in tight.primitives:
        assert p.spread.speed_std <= 0.3 * 0.03 and p.spread.turn_rate_std <= 0.3 * 0.1


def test_a_bad_profile_is_refused_before_the_archive_is_read(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    (run / "config.yaml").write_text("name: x\n")
    (run / "archive.npz").write_bytes(b"not an archive")
    code = main(["export", str(run), "--name", "lab", "--version", "1.0.0", "--out", str(tmp_path / "o"),
                 "--certify", str(_profile(tmp_path, "eval: {scenarios: 1}\n"))])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "at least 2 scenarios" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()
