"""`dyret export --grid TxS`: a library whose grid is coarser than the run's (docs/robustness.md, "A grid the
labels keep"). One gait per library cell, of those that passed every filter the one labelled nearest the cell's centre; certification's tolerance is
one cell of the library's grid; labels stay the run's."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from library_support import DIMS, EVAL, RANGES, TINY_SUITE, make_run_dir

from dyretkit.cli import main
from dyretkit.evolve.rundir import ArchiveSnapshot, load_archive
from dyretkit.library.certify import certify
from dyretkit.library.grid import label_cells, library_cells, one_per_cell
from dyretkit.library.loader import load_library
from dyretkit.library.robustness import cell_width, load_suite, run_suite

R = {k: (float(v[0]), float(v[1])) for k, v in RANGES.items()}
SUITE = TINY_SUITE


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return make_run_dir(tmp_path_factory.mktemp("grid") / "run", earlier=True)


@pytest.fixture()
def suite_file(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(SUITE)
    return p


def _snap(turn, speed, nf, index=None):
    n = len(turn)
    return ArchiveSnapshot(index=np.arange(n) if index is None else np.asarray(index), genes=np.zeros((n, 3)),
                           params=np.arange(n, dtype=np.float64)[:, None, None] * np.ones((n, 12, 5)),
                           fitness=np.asarray(nf, dtype=np.float64), normalized_fitness=np.asarray(nf, dtype=np.float64),
                           time_upright=np.full(n, 10.0), fallen=np.zeros(n, dtype=bool),
                           turn_rate=np.asarray(turn, dtype=np.float64), speed=np.asarray(speed, dtype=np.float64),
                           layout=np.array(["simple"] * n))


def test_a_label_lands_in_the_cell_the_archive_gives_it_on_that_grid():
    # box [-1, 1] x [-0.3, 0.3] on 4 x 3: turn edges -1, -0.5, 0, 0.5, 1; speed edges -0.3, -0.1, 0.1, 0.3
    turn = np.array([-1.0, -0.5, -0.5 - 1e-3, 0.0, 0.999, 1.0, 7.0, -7.0, 0.25])
    speed = np.array([-0.3, 0.1, 0.1 - 1e-3, 0.0, 0.3, 0.31, -9.0, 9.0, -0.1])
    want_t = np.array([0, 1, 0, 2, 3, 3, 3, 0, 2])
    want_s = np.array([0, 2, 1, 1, 2, 2, 0, 2, 1])
    np.testing.assert_array_equal(label_cells(turn, speed, [4, 3], R), want_t * 3 + want_s)


def test_on_the_runs_own_grid_a_label_is_in_its_archive_cell(run_dir):
    snap = load_archive(run_dir / "archive.npz")
    np.testing.assert_array_equal(label_cells(snap.turn_rate, snap.speed, DIMS, R), snap.index)
    # and the same grid keeps the run's cells as they are, whatever the labels say
    odd = _snap([0.9, -0.9], [0.2, -0.2], [0.5, 0.5], index=[7, 3])
    np.testing.assert_array_equal(library_cells(odd, DIMS, DIMS, R), [7, 3])
    assert library_cells(odd, DIMS, [2, 2], R).tolist() == [3, 0]


def test_one_gait_per_cell_is_the_one_labelled_nearest_its_centre():
    # a 2 x 2 grid over the box: cell 3 is turn [0, 1] x speed [0, 0.3], centre (0.5, 0.15); cell 0's (-0.5, -0.15)
    turn = [0.0, 0.375, 0.625, 0.75, -0.5, -0.5, -0.875]
    speed = [0.0, 0.15, 0.15, 0.2, -0.15, -0.15, -0.15]
    nf = [0.99, 0.1, 0.5, 0.9, 0.3, 0.3, 0.8]
    snap = _snap(turn, speed, nf)
    cells = label_cells(snap.turn_rate, snap.speed, [2, 2], R)
    assert cells.tolist() == [3, 3, 3, 3, 0, 0, 0]
    picked, merged = one_per_cell(snap, cells, [2, 2], R)
    assert merged == 5 and picked.index.tolist() == [0, 3]
    # cell 0: rows 4 and 5 sit on the centre with equal fitness, the first wins over the fitter row 6;
    # cell 3: rows 1 and 2 are equally near the centre (an eighth of its 1.0 width), the fitter row 2 wins, and
    # standing still (row 0, the fittest) loses
    assert picked.params[:, 0, 0].tolist() == [4.0, 2.0]
    assert picked.normalized_fitness.tolist() == [0.3, 0.5]


def _centre_distance(p, dims):
    c = label_cells(np.array([p.turn_rate]), np.array([p.speed]), dims, R)[0]
    wt, ws = 2.0 / dims[0], 0.6 / dims[1]
    it, isp = divmod(int(c), dims[1])
    return int(c), float(np.hypot((p.turn_rate - (-1 + (it + 0.5) * wt)) / wt, (p.speed - (-0.3 + (isp + 0.5) * ws)) / ws))


def test_a_coarser_grid_keeps_the_most_central_gait_of_each_cell_with_the_runs_labels(tmp_path, run_dir, capsys):
    out = tmp_path / "libs"
    assert main(["export", str(run_dir), "--name", "fine", "--version", "1.0.0", "--out", str(out)]) == 0
    assert main(["export", str(run_dir), "--name", "coarse", "--version", "1.0.0", "--out", str(out),
                 "--grid", "5x4"]) == 0
    fine, coarse = load_library(out / "fine" / "1.0.0"), load_library(out / "coarse" / "1.0.0")
    assert [d["bins"] for d in coarse.manifest["descriptors"]] == [5, 4]
    assert coarse.manifest["grid"]["dims"] == [5, 4]
    assert cell_width(coarse) == pytest.approx((0.4, 0.15))
    # by hand: bin every exported fine gait on 5 x 4, keep the one nearest its cell's centre
    want, dist = {}, {}
    for p in fine.primitives:
        c, d = _centre_distance(p, [5, 4])
        if c not in want or d < dist[c]:
            want[c], dist[c] = p, d
    assert len(want) < len(fine.primitives), "the fixture must merge gaits"
    assert {p.cell for p in coarse.primitives} == set(want)
    for p in coarse.primitives:
        q = want[p.cell]
        assert p.id == f"p{p.cell:04d}"
        assert p.params.tobytes() == q.params.tobytes()
        assert (p.turn_rate, p.speed, p.fitness, p.normalized_fitness) == (q.turn_rate, q.speed, q.fitness,
                                                                          q.normalized_fitness)
    sel = coarse.manifest["selection"]
    assert sel["run_grid_dims"] == DIMS and sel["exported"] == len(want)
    assert sel["merged_in_cell"] == len(fine.primitives) - len(want)
    assert "--grid 5x4" in coarse.manifest["provenance"]["export"]["command_line"]
    assert "run_grid_dims" not in fine.manifest["selection"]
    capsys.readouterr()
    assert main(["library", "inspect", str(out / "coarse" / "1.0.0"), "--no-png"]) == 0
    text = capsys.readouterr().out
    assert f"{sel['merged_in_cell']} left out for a gait nearer their cell's centre" in text and "5 x 4 grid" in text
    assert main(["library", "validate", str(out / "coarse" / "1.0.0"), "--resimulate", "40"]) == 0
    # a diff across grids says up front that its ids name different cells; within one grid it does not
    capsys.readouterr()
    assert main(["library", "diff", str(out / "fine" / "1.0.0"), str(out / "coarse" / "1.0.0")]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[2].startswith("grids differ (20x20 -> 5x4)") and "cells are not comparable" in text
    assert main(["library", "diff", str(out / "fine" / "1.0.0"), str(out / "fine" / "1.0.0")]) == 0
    assert "grids differ" not in capsys.readouterr().out


def test_certification_on_a_coarser_grid_allows_one_of_its_cells(tmp_path, run_dir, suite_file):
    out = tmp_path / "libs"
    args = ["export", str(run_dir), "--out", str(out), "--certify", str(suite_file), "--workers", "1",
            "--version", "1.0.0"]
    assert main([*args, "--name", "fine"]) == 0
    assert main([*args, "--name", "coarse", "--grid", "10x10"]) == 0
    fine, coarse = load_library(out / "fine" / "1.0.0"), load_library(out / "coarse" / "1.0.0")
    snap = load_archive(run_dir / "archive.npz")
    up = np.flatnonzero(~snap.fallen)
    suite = load_suite(str(suite_file))
    wide = certify(snap.params[up], snap.turn_rate[up], snap.speed[up], EVAL, suite, (0.2, 0.06), workers=1)
    passed = up[wide.passed]
    assert len(passed) > len(fine.primitives), "the fixture must hold gaits only the coarse cell lets through"
    best, dist = {}, {}
    for i in passed:
        c, d = _centre_distance(SimpleNamespace(turn_rate=snap.turn_rate[i], speed=snap.speed[i]), [10, 10])
        if c not in best or d < dist[c]:
            best[c], dist[c] = i, d
    assert {p.cell for p in coarse.primitives} == set(best)
    for p in coarse.primitives:
        assert p.params.tobytes() == snap.params[best[p.cell]].tobytes()
    # the benchmark on the same suite and the library's own grid: every gait holds
    report = run_suite(coarse, suite, workers=1)
    assert all(c.within_cell == 1.0 and c.fell == 0.0 for c in report.conditions)


def test_earlier_elites_are_tried_only_for_library_cells_still_empty(tmp_path, run_dir, suite_file):
    out = tmp_path / "libs"
    assert main(["export", str(run_dir), "--name", "c", "--version", "1.0.0", "--out", str(out), "--certify",
                 str(suite_file), "--workers", "1", "--grid", "7x7", "--fallback", "1"]) == 0
    lib = load_library(out / "c" / "1.0.0")
    CELL7 = (2.0 / 7, 0.6 / 7)  # noqa: N806 - one cell of the 7 x 7 grid
    final = load_archive(run_dir / "archive.npz")
    earlier = load_archive(run_dir / "snapshots" / "gen_00001.npz")
    suite = load_suite(str(suite_file))
    up = np.flatnonzero(~final.fallen)
    ok = certify(final.params[up], final.turn_rate[up], final.speed[up], EVAL, suite, CELL7, workers=1).passed
    filled = set(label_cells(final.turn_rate[up[ok]], final.speed[up[ok]], [7, 7], R).tolist())
    keys = {final.params[i].tobytes() for i in range(len(final))}
    second = [i for i in range(len(earlier)) if not earlier.fallen[i] and earlier.params[i].tobytes() not in keys]
    open_rows = [i for i in second
                 if int(label_cells(earlier.turn_rate[[i]], earlier.speed[[i]], [7, 7], R)[0]) not in filled]
    assert len(open_rows) < len(second), "the fixture must hold a runner-up whose library cell is filled"
    sel = lib.manifest["selection"]
    assert sel["fallback_candidates"] == len(open_rows)
    rows = np.array(open_rows)
    ok2 = certify(earlier.params[rows], earlier.turn_rate[rows], earlier.speed[rows], EVAL, suite, CELL7,
                  workers=1).passed
    added = set(label_cells(earlier.turn_rate[rows[ok2]], earlier.speed[rows[ok2]], [7, 7], R).tolist())
    assert added, "the fixture must refill a library cell"
    assert {p.cell for p in lib.primitives} == filled | added
    assert sel["exported"] == len(lib.primitives) == len(filled | added)


@pytest.mark.parametrize("text", ["10", "0x5", "axb", "5x5x5", "1001x2", "-3x4", "x"])
def test_a_bad_grid_is_one_line_and_writes_nothing(tmp_path, run_dir, capsys, text):
    out = tmp_path / "libs"
    code = main(["export", str(run_dir), "--name", "g", "--version", "1.0.0", "--out", str(out), "--grid", text])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--grid" in err
    assert not out.exists()


@pytest.mark.parametrize("grid", [(0, 5), (5,), (5, 5, 5), (2.5, 4), (True, 4), ("10", "10"), (10, 1001)])
def test_a_bad_grid_through_the_api_is_one_line(tmp_path, run_dir, grid):
    from dyretkit.errors import UserError
    from dyretkit.library.export import build_library

    with pytest.raises(UserError, match="--grid"):
        build_library(run_dir, "g", "1.0.0", grid=grid)


def test_the_selection_summary_of_a_regridded_library_is_printable():
    from dyretkit.library.report import selection_summary

    sel = {"excluded_fallen": 1, "excluded_below_min": 0, "min_normalized_fitness": 0.0,
           "excluded_outside_limits": 0, "archive_elites": 9, "run_grid_dims": [20, 20], "merged_in_cell": 4}
    text = selection_summary(sel)
    assert text.endswith("one per cell of a grid other than the run's [20, 20]: 4 left out for a gait nearer "
                         "their cell's centre")
    json.dumps(sel)
