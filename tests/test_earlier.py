"""Earlier elites (`dyret export --fallback K`, library/earlier.py): which gaits of a run's snapshots are
offered to an empty cell, in which order; on hand-made snapshots, no simulation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dyretkit.evolve.rundir import ArchiveSnapshot, save_archive
from dyretkit.library.earlier import concat, earlier_rounds, snapshot_files, take


def _snap(cells, tags, fallen=None, genes_width=12) -> ArchiveSnapshot:
    """Elites whose params are filled with their tag, so a gait is recognised by one number."""
    n = len(cells)
    return ArchiveSnapshot(
        index=np.array(cells, dtype=np.int64), genes=np.full((n, genes_width), 0.5),
        params=np.array([np.full((5, 12), float(t)) for t in tags]), fitness=np.array(tags, dtype=float),
        normalized_fitness=np.full(n, 0.5), time_upright=np.full(n, 10.0),
        fallen=np.array(fallen if fallen is not None else [False] * n), turn_rate=np.array(tags, dtype=float) / 100,
        speed=np.zeros(n), layout=np.array(["complex"] * n), speed_std=np.array(tags, dtype=float) / 1000,
        turn_rate_std=np.zeros(n), fall_rate=np.zeros(n), scenarios=np.full(n, 8))


def _tags(s: ArchiveSnapshot) -> list[tuple[int, int]]:
    return [(int(c), int(p[0, 0])) for c, p in zip(s.index, s.params, strict=True)]


def _run(tmp_path: Path, snaps: dict[str, ArchiveSnapshot]) -> Path:
    for name, s in snaps.items():
        save_archive(tmp_path / "snapshots" / name, s)
    return tmp_path


def test_rounds_offer_each_cell_its_newest_distinct_upright_earlier_elites(tmp_path):
    final = _snap([1, 2, 3], [10, 20, 30])
    run = _run(tmp_path, {
        "gen_00000.npz": _snap([1, 2, 3], [11, 21, 31], genes_width=3),
        "gen_00005.npz": _snap([1, 2, 3, 4], [12, 20, 32, 40], fallen=[False, False, True, False]),
        "gen_00010.npz": _snap([1, 2, 3], [12, 22, 30]),
        "gen_00015.npz": _snap([1, 2, 3], [10, 20, 30]),  # the final archive again: nothing new
    })
    rounds = earlier_rounds(run, final, depth=5)
    # newest first per cell; a genome already offered (or the final elite) is not offered again; a
    # fallen one never; a cell the final archive lacks is offered too
    assert [_tags(r) for r in rounds] == [
        [(1, 12), (2, 22), (3, 31), (4, 40)],
        [(1, 11), (2, 21)],
    ]
    # each row keeps its own label and statistics, whichever snapshot it came from
    r0 = rounds[0]
    assert r0.turn_rate.tolist() == [0.12, 0.22, 0.31, 0.40]
    assert r0.speed_std.tolist() == [0.012, 0.022, 0.031, 0.040]
    assert r0.genes.shape == (4, 12) and np.isnan(r0.genes[2, 3:]).all()  # cell 3's came from a Simple stage
    assert rounds[1].genes.shape == (2, 3)  # one snapshot: its own width
    assert [_tags(r) for r in earlier_rounds(run, final, depth=1)] == [_tags(rounds[0])]
    assert earlier_rounds(run, final, depth=0) == []


def test_only_snapshot_names_the_run_writes_are_read_newest_first(tmp_path):
    run = _run(tmp_path, {"gen_00003.npz": _snap([1], [1]), "gen_00120.npz": _snap([1], [2]),
                          "gen_00045.npz": _snap([1], [3])})
    (run / "snapshots" / "gen_7.npz").write_bytes(b"")  # too short a number: not the run's name
    (run / "snapshots" / "notes.npz").write_bytes(b"")
    (run / "snapshots" / "gen_00009.npz.tmp").write_bytes(b"")
    assert [p.name for p in snapshot_files(run)] == ["gen_00120.npz", "gen_00045.npz", "gen_00003.npz"]
    assert snapshot_files(tmp_path / "nowhere") == []
    assert earlier_rounds(tmp_path / "nowhere", _snap([1], [9]), depth=3) == []


def test_take_and_concat_keep_rows_and_pad_genes_of_narrower_stages():
    a, b = _snap([1, 2], [10, 20]), _snap([3], [30], genes_width=3)
    b.genes = np.ones((1, 3), dtype=np.int64)  # whole-number genes, as a file may hold them (load_archive allows it)
    t = take(a, np.array([1]))
    assert _tags(t) == [(2, 20)] and t.speed_std.tolist() == [0.02]
    c = concat([a, b])
    assert _tags(c) == [(1, 10), (2, 20), (3, 30)] and c.genes.shape == (3, 12)
    assert np.all(np.isnan(c.genes[2, 3:])) and np.all(c.genes[2, :3] == 1.0) and not np.isnan(c.genes[:2]).any()
    assert c.scenarios.tolist() == [8, 8, 8] and len(concat([b])) == 1


def test_depth_zero_reads_no_snapshot_and_a_gait_is_known_by_its_values(tmp_path):
    run = _run(tmp_path, {"gen_00001.npz": _snap([1, 2], [10, 11])})
    (run / "snapshots" / "gen_00002.npz").write_bytes(b"corrupt")  # read only when asked for
    final = _snap([1], [10])
    assert earlier_rounds(run, final, depth=0) == []
    (run / "snapshots" / "gen_00002.npz").unlink()
    # the final elite stored with integer params (a file another tool wrote) is still the same gait
    final.params = final.params.astype(np.int64)
    rounds = earlier_rounds(run, final, depth=3)
    assert [_tags(r) for r in rounds] == [[(2, 11)]]
