"""Analysis, table and figures of an experiment directory built from synthetic run directories (the run
directory contract of `dyret evolve`), through `dyret experiment --report-only`."""

import csv
import fcntl
import json
import os

import matplotlib.image as mpimg
import numpy as np
import pytest
from test_experiment_metrics import snapshot

from dyretkit.cli import main
from dyretkit.errors import UserError
from dyretkit.evolve.rundir import save_archive
from dyretkit.experiment.analysis import analyse, load_run
from dyretkit.experiment.design import Experiment, run_seed
from dyretkit.experiment.figures import map_generations, representative
from dyretkit.experiment.findings import paper_findings

DIMS = (2, 2)


def write_run(d, maps_by_gen: dict[int, dict], upgrades=(), complete=True, seed=0, dims=DIMS):
    """A run directory: run.json, metrics.csv (generation, evals, stage) and snapshots/gen_XXXXX.npz."""
    d.mkdir(parents=True)
    for gen, cells in maps_by_gen.items():
        save_archive(d / "snapshots" / f"gen_{gen:05d}.npz", snapshot(cells))
    stage_of = {g: sum(g > u for u in upgrades) for g in maps_by_gen}
    rows = ["generation,evals,stage"] + [f"{g},{10 + 10 * g},{stage_of[g]}" for g in sorted(maps_by_gen)]
    (d / "metrics.csv").write_text("\n".join(rows) + "\n")
    (d / "run.json").write_text(json.dumps({
        "complete": complete, "seed": seed, "generation": max(maps_by_gen),
        "grid": {"dims": list(dims), "ranges": {"turn_rate": [-1.0, 1.0], "speed": [-0.3, 0.3]}},
        "upgrades": [{"generation": u} for u in upgrades]}))


# final maps per run (generation 2); generation 0 holds cell 0 only, at half the final value
FINAL = {
    "simple-rep01": {0: (1.0, False)},
    "simple-rep02": {0: (0.8, False), 1: (0.9, True)},
    "simple-rep03": {0: (0.6, False), 2: (0.2, False)},
    "incremental-rep01": {0: (0.5, False), 1: (0.4, False), 2: (0.4, False), 3: (0.1, False)},
    "incremental-rep02": {0: (0.5, False), 1: (0.2, False), 2: (0.1, False)},
    "incremental-rep03": {0: (0.25, False), 1: (0.4, False), 3: (0.2, False)},
}
# reference (max per cell, fallen excluded): cell0 1.0, cell1 0.4, cell2 0.4, cell3 0.2


def expected_reliability(cells):
    ref = {0: 1.0, 1: 0.4, 2: 0.4, 3: 0.2}
    return sum(v / ref[c] for c, (v, fell) in cells.items() if not fell) / 4


@pytest.fixture()
def experiment_dir(tmp_path):
    out = tmp_path / "exp"
    exp = Experiment(configs=["simple", "incremental"], reps=3, seed=1, evals=20, init=10, snapshot_every=1,
                     command_lines=["dyret experiment (synthetic)"])
    exp.save(out)
    for name, final in FINAL.items():
        gen0 = {0: (final[0][0] / 2, False)}
        gen1 = {c: (v * 0.9, f) for c, (v, f) in final.items()}
        write_run(out / "runs" / name, {0: gen0, 1: gen1, 2: final}, upgrades=(1,) if "incremental" in name else ())
    return out


def test_analysis_uses_one_reference_over_all_runs(experiment_dir):
    runs = [load_run(experiment_dir / "runs" / n, config=n.split("-")[0]) for n in FINAL]
    an = analyse(runs)
    np.testing.assert_allclose(an.reference, [1.0, 0.4, 0.4, 0.2])
    for name, cells in FINAL.items():
        config = name.split("-")[0]
        got = an.values(config, "reliability")[int(name[-2:]) - 1]
        assert got == pytest.approx(expected_reliability(cells)), name
    assert runs[3].upgrades == [1] and runs[0].upgrades == []
    assert map_generations(an) == [0, 1, 2]
    # simple finals: reliability 0.25, 0.2, 0.4 -> median 0.25 is rep01
    assert representative(an, "simple").name == "simple-rep01"


def test_report_only_writes_table_and_figures(experiment_dir, capsys):
    assert main(["experiment", "--report-only", "--out", str(experiment_dir)]) == 0
    with open(experiment_dir / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    final = {(r["metric"], r["config"]): r for r in rows if r["section"] == "final" and r["kind"] == "summary"}
    simple = sorted(expected_reliability(FINAL[f"simple-rep0{i}"]) for i in (1, 2, 3))
    assert float(final[("reliability", "simple")]["median"]) == pytest.approx(simple[1])
    q25, q75 = np.percentile(simple, [25, 75])
    assert float(final[("reliability", "simple")]["iqr"]) == pytest.approx(q75 - q25, rel=1e-5)
    # paper precision (plain mean normalised fitness of filled cells) of the simple runs: 1.0, 0.8, 0.4
    assert float(final[("paper_precision", "simple")]["median"]) == pytest.approx(0.8)
    initial = {(r["metric"], r["config"]): r for r in rows if r["section"] == "initial" and r["kind"] == "summary"}
    assert initial[("paper_coverage", "incremental")]["median"] == "0.25"  # one cell of four at generation 0
    pairs = [r for r in rows if r["kind"] == "pairwise"]
    assert len(pairs) == 2 * 6  # two sections x six metrics x one pair
    assert all(r["significant"] == "0" for r in pairs)  # 3 vs 3 cannot reach p < 0.001
    md = (experiment_dir / "results.md").read_text()
    assert "| reliability |" in md and "incremental" in md and "partial" not in md
    for name in ("fig3_maps", "fig4_metrics", "fig4_paper_metrics", "fig5_initial", "fig5_paper_initial"):
        img = mpimg.imread(experiment_dir / "figures" / f"{name}.png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 300
        assert img.std() > 0.01  # not a blank canvas
    with open(experiment_dir / "metrics.csv") as fh:
        per_gen = list(csv.DictReader(fh))
    assert len(per_gen) == 6 * 3 and {r["generation"] for r in per_gen} == {"0", "1", "2"}
    assert "results:" in capsys.readouterr().out


def test_incomplete_runs_are_left_out_and_said(experiment_dir, capsys):
    rj = experiment_dir / "runs" / "incremental-rep03" / "run.json"
    doc = json.loads(rj.read_text())
    rj.write_text(json.dumps({**doc, "complete": False}))
    assert main(["experiment", "--report-only", "--out", str(experiment_dir)]) == 0
    assert "partial: 5 of 6 runs complete" in (experiment_dir / "results.md").read_text()
    assert "incremental-rep03" in capsys.readouterr().out


def test_different_experiment_in_directory_is_refused(experiment_dir, capsys):
    code = main(["experiment", "--configs", "simple,incremental", "--reps", "3", "--evals", "99", "--init", "10",
                 "--out", str(experiment_dir)])
    assert code == 2
    err = capsys.readouterr().err
    assert "different experiment" in err and "evals" in err


def test_second_experiment_on_a_directory_is_refused(experiment_dir, capsys):
    fd = os.open(experiment_dir / ".lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        code = main(["experiment", "--configs", "simple,incremental", "--reps", "3", "--evals", "20", "--init", "10",
                     "--out", str(experiment_dir)])
        assert code == 2
    finally:
        os.close(fd)
    assert "experiment directory is in use by another process" in capsys.readouterr().err


def test_seeds_are_recorded_and_stable_when_configs_are_added():
    a = Experiment(configs=["simple", "complex"], reps=2, seed=1, evals=None, init=None, snapshot_every=1)
    b = Experiment(configs=["medium", "simple", "complex"], reps=3, seed=1, evals=None, init=None, snapshot_every=1)
    sa = {r.name: r.seed for r in a.runs()}
    sb = {r.name: r.seed for r in b.runs()}
    assert all(sb[k] == v for k, v in sa.items())
    assert len(set(sb.values())) == len(sb)
    assert sa["simple-rep01"] == run_seed(1, "simple", 1) != run_seed(2, "simple", 1)
    doc = a.to_dict()
    assert [r["seed"] for r in doc["runs"]] == list(sa.values())
    assert doc["runs"][0]["dir"] == "runs/simple-rep01"


def _cells(values: dict[int, float]) -> dict:
    return {c: (v, False) for c, v in values.items()}


def test_paper_findings_on_constructed_runs(tmp_path):
    """Ten-cell maps built so that every finding holds, then one broken on purpose."""
    gens = range(5)
    maps = {
        "simple": {g: _cells({0: 0.9, 1: 0.9}) for g in gens},
        "medium": {g: _cells({0: 0.6, 1: 0.6, 2: 0.6}) for g in gens},
        "complex": {g: _cells({c: 0.3 for c in range(min(6, g + 2))}) for g in gens},
        # upgrade after generation 2: coverage 2, 2, 2, then 5, 7 cells
        "incremental": {g: _cells({0: 0.9, 1: 0.9} | ({c: 0.5 for c in range(2, 2 + 3 * (g - 2) - (g == 4))}
                                                     if g > 2 else {})) for g in gens},
    }
    runs = []
    for config, by_gen in maps.items():
        d = tmp_path / f"{config}-rep01"
        write_run(d, by_gen, upgrades=(2,) if config == "incremental" else (), dims=(2, 5))
        runs.append(load_run(d, config=config))
    found = {(f.claim, f.metric): f for f in paper_findings(analyse(runs))}
    assert found[("static precision Simple > Medium > Complex", "precision")].holds is True
    assert found[("static precision Simple > Medium > Complex", "paper_precision")].holds is True
    assert found[("coverage Complex highest among the static configurations", "coverage")].holds is True
    up = found[("incremental: coverage rises faster after the upgrade at generation 2", "coverage")]
    assert up.holds is True and "0.0000 in the 2 before" in up.detail
    early = found[("incremental: reliability above Complex early in the run", "reliability")]
    assert early.holds is True and "2 of 2" in early.detail

    # medium made better than simple: the precision order no longer holds
    d = tmp_path / "medium-rep01"
    for gen in gens:
        save_archive(d / "snapshots" / f"gen_{gen:05d}.npz", snapshot(_cells({0: 1.0, 1: 1.0, 2: 1.0})))
    runs[1] = load_run(d, config="medium")
    found = {(f.claim, f.metric): f for f in paper_findings(analyse(runs))}
    assert found[("static precision Simple > Medium > Complex", "paper_precision")].holds is False


def test_experiment_may_grow_but_not_change():
    old = Experiment(configs=["simple", "complex"], reps=3, seed=1, evals=20, init=10, snapshot_every=1)
    grown = Experiment(configs=["simple", "complex", "medium"], reps=5, seed=1, evals=20, init=10, snapshot_every=1)
    assert grown.mismatch(old) == []
    assert {r.name: r.seed for r in old.runs()}.items() <= {r.name: r.seed for r in grown.runs()}.items()
    fewer = Experiment(configs=["simple"], reps=2, seed=1, evals=20, init=10, snapshot_every=1)
    msgs = " ".join(fewer.mismatch(old))
    assert "complex in the directory but not asked" in msgs and "reps: 3 in the directory, 2 asked" in msgs
    other = Experiment(configs=["simple", "complex"], reps=3, seed=2, evals=20, init=11, snapshot_every=1)
    assert [m.split(":")[0] for m in other.mismatch(old)] == ["seed", "init"]


def test_a_run_with_a_malformed_descriptor_range_is_refused_in_one_line(tmp_path):
    """A range that is not [low, high] is named when the run is loaded, not met later as a broken extent
    in a figure."""
    d = tmp_path / "simple-rep01"
    write_run(d, {0: {0: (1.0, False)}})
    meta = json.loads((d / "run.json").read_text())
    meta["grid"]["ranges"]["speed"] = [-0.3]
    (d / "run.json").write_text(json.dumps(meta))
    with pytest.raises(UserError, match=r"run.json: grid.ranges.turn_rate and .speed must be \[low, high\]"):
        load_run(d)
