"""The evolution loop on real (short) MuJoCo evaluations: upgrades, the stage schedule, the run directory,
resume after kill -9, and Dask against local workers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import fields

import numpy as np
import pytest
import yaml

from dyretkit.errors import UserError
from dyretkit.evolve import load_config, run_evolution
from dyretkit.evolve.backend import LocalBackend
from dyretkit.evolve.run import _Run, elites_of
from dyretkit.evolve.rundir import ArchiveSnapshot, load_archive
from dyretkit.gait import PARAMS, setpoints
from dyretkit.robot import load_meta

AMP = PARAMS.index("amplitude")
TINY = """
name: tiny
evals: 96
init: 16
batch: 8
stages:
  - {layout: simple, until: "1/3"}
  - {layout: medium, until: "2/3"}
  - {layout: complex}
checkpoint_every: 1
eval: {duration_s: 0.5}
"""


# the same run with robust labels (3 scenarios each, screened by the first): everything that holds for the
# nominal run holds for it too
ROBUST_TINY = TINY.replace("eval: {duration_s: 0.5}", "eval: {duration_s: 0.5, scenarios: 3, spread_penalty: 0.5}")
# and with the spread dividing the fitness (sim/robust.yaml's rule): the screen inverts it to compare
DIVIDE_TINY = ROBUST_TINY.replace("spread_penalty: 0.5}", "spread_penalty: 4.0, spread_rule: divide}")
TINY_CONFIGS = {"nominal": TINY, "robust": ROBUST_TINY, "robust-divide": DIVIDE_TINY}


@pytest.fixture(scope="module", params=list(TINY_CONFIGS))
def tiny_path(request, tmp_path_factory):
    p = tmp_path_factory.mktemp("cfg") / "tiny.yaml"
    p.write_text(TINY_CONFIGS[request.param])
    return p


@pytest.fixture(scope="module")
def reference(tiny_path, tmp_path_factory):
    """One uninterrupted local run (2 worker processes) that the other runs must reproduce exactly. Twelve
    generations, so that a run killed after its second checkpoint still has ten to go even on a quiet machine."""
    out = tmp_path_factory.mktemp("ref") / "run"
    return run_evolution(load_config(tiny_path), out, workers=2, progress=False)


def _assert_same_archive(a: ArchiveSnapshot, b: ArchiveSnapshot) -> None:
    assert len(a) == len(b) > 0
    for f in fields(ArchiveSnapshot):
        assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), f.name


def _leg_cols(joint_type: int) -> dict[str, int]:
    meta = load_meta()
    return {leg: meta.joints.index(f"{leg}_j{joint_type}") for leg in meta.legs}


def _tied(params: np.ndarray, legs: list[str]) -> np.ndarray:
    """Per genome: do these legs share every amplitude (all three joint types)?"""
    out = np.ones(len(params), dtype=bool)
    for jt in range(3):
        cols = [_leg_cols(jt)[leg] for leg in legs]
        amps = params[:, AMP][:, cols]
        out &= np.all(amps == amps[:, :1], axis=1)
    return out


def test_upgrade_keeps_every_phenotype_and_then_frees_new_genes(tiny_path, tmp_path):
    cfg = load_config(tiny_path)
    run = _Run(cfg, tmp_path, "local", None, "test")
    backend = LocalBackend(cfg.eval, workers=1)
    try:
        run.generation(backend)
        run.generation(backend)
    finally:
        backend.close()
    plan = run.plan
    meta = load_meta()
    left = [leg for leg in meta.legs if meta.side[leg] == "left"]
    right = [leg for leg in meta.legs if meta.side[leg] == "right"]
    t = np.linspace(0.0, 3.0, 151)

    before = elites_of(run.archive)
    sp_before = setpoints(plan.layouts[0].params(plan.project(0, before["solution"])), t)
    run.emitter.next_size = 200
    kids = plan.params(run.emitter.ask())
    assert _tied(kids, list(meta.legs)).all()  # simple: every leg moves alike

    run.st.done = run.ends[0]
    events = run.maybe_upgrade()
    assert [(e["from"], e["to"]) for e in events] == [("simple", "medium")]
    after = elites_of(run.archive)
    for key in ("index", "solution", "objective", "measures", "normalized_fitness", "fallen"):
        assert np.array_equal(before[key], after[key]), key
    # same setpoints, bit for bit, read through the new stage's layout and through the final one
    assert np.array_equal(setpoints(plan.layouts[1].params(plan.project(1, after["solution"])), t), sp_before)
    assert np.array_equal(setpoints(plan.params(after["solution"]), t), sp_before)

    kids = plan.params(run.emitter.ask())
    assert _tied(kids, left).all() and _tied(kids, right).all()  # medium ties each side...
    assert (~_tied(kids, list(meta.legs))).mean() > 0.9  # ...but the sides now differ

    run.st.done = run.ends[1]
    assert [e["to"] for e in run.maybe_upgrade()] == ["complex"]
    assert np.array_equal(elites_of(run.archive)["solution"], before["solution"])
    kids = plan.params(run.emitter.ask())
    assert (~_tied(kids, left)).mean() > 0.9  # complex: front and back leg of a side part ways
    assert np.all((plan.project(2, run.emitter.ask()) >= 0) & (plan.project(2, run.emitter.ask()) <= 1))


def test_stage_schedule_fires_at_configured_evaluation_counts(tmp_path):
    p = tmp_path / "sched.yaml"
    p.write_text("""
evals: 50
init: 10
batch: 7
stages:
  - {layout: simple, until: 0.3}
  - {layout: medium, until: 0.7}
  - {layout: complex}
snapshots: [0]
eval: {duration_s: 0.3}
""")
    res = run_evolution(load_config(p), tmp_path / "run", workers=1, progress=False)
    assert [u["evals_after_init"] for u in res.upgrades] == [15, 35]
    assert [u["reason"] for u in res.upgrades] == ["schedule", "schedule"]
    done = [r["evals_after_init"] for r in res.metrics]
    assert 15 in done and 35 in done and done[-1] == 50  # generations are cut to land on the boundary
    for r in res.metrics:
        assert r["stage"] == (0 if r["evals_after_init"] <= 15 else 1 if r["evals_after_init"] <= 35 else 2)
    assert set(res.archive.layout) <= {"simple", "medium", "complex"}


def test_adaptive_trigger_upgrades_a_stalled_stage_early(tmp_path):
    p = tmp_path / "adaptive.yaml"
    p.write_text("""
evals: 24
init: 8
batch: 4
stages:
  - {layout: simple, until: 0.9}
  - {layout: complex}
adaptive: {window: 2, min_improvement: 100.0}
eval: {duration_s: 0.3}
""")
    res = run_evolution(load_config(p), tmp_path / "run", workers=1, progress=False)
    # no archive grows 100-fold in 2 generations: the stage ends after its window, long before 90 %
    assert [(u["generation"], u["reason"]) for u in res.upgrades] == [(2, "adaptive")]
    assert [r["stage"] for r in res.metrics] == [0, 0, 0] + [1] * 4


def _rgb(png):
    import matplotlib.image

    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
    return matplotlib.image.imread(png)[..., :3]


def _assert_figure(png) -> None:
    """A real figure: of a readable size, and not a blank canvas."""
    img = _rgb(png)
    assert img.shape[0] >= 200 and img.shape[1] >= 200, img.shape
    assert img.std() > 0.05 and (img < 0.9).mean() > 0.02, png


def _ink(png) -> float:
    """Share of pixels that are coloured (not white/grey): the heatmap's filled cells."""
    img = _rgb(png)
    return float((img.max(axis=-1) - img.min(axis=-1) > 0.2).mean())


def test_run_directory_contents(reference):
    out = reference.out_dir
    cfg = reference.config
    assert yaml.safe_load((out / "config.yaml").read_text()) == cfg.to_dict()
    run = json.loads((out / "run.json").read_text())
    assert run["complete"] is True and run["evals"] == 96 and run["init"] == 16 and run["seed"] == 0
    assert run["evaluations_done"] == 112 and run["generation"] == 12 and run["final_layout"] == "complex"
    assert [s["layout"] for s in run["stages"]] == ["simple", "medium", "complex"]
    assert set(run["layouts"]) == {"simple", "medium", "complex"} and run["grid"]["dims"] == [20, 20]
    assert len(run["model"]["sha256"]) == 64
    lines = (out / "metrics.csv").read_text().splitlines()
    assert lines[0].split(",")[:8] == ["generation", "evals", "evals_after_init", "stage", "layout", "coverage",
                                       "precision", "reliability"]
    assert len(lines) == 1 + 13
    final = load_archive(out / "archive.npz")
    _assert_same_archive(final, reference.archive)
    assert final.genes.shape[1] == 12
    # default snapshots: the initial population, the archive as each stage left it, and the end
    snaps = sorted(p.name for p in (out / "snapshots").iterdir())
    assert snaps == ["gen_00000.npz", "gen_00004.npz", "gen_00008.npz", "gen_00012.npz"]
    assert load_archive(out / "snapshots" / "gen_00004.npz").genes.shape[1] == 3  # still the simple layout
    assert load_archive(out / "snapshots" / "gen_00008.npz").genes.shape[1] == 6
    _assert_figure(out / "heatmap_final.png")
    _assert_figure(out / "heatmap_gen_00000.png")
    _assert_figure(out / "metrics.png")
    # the final heatmap shows more filled cells than the initial population's
    assert _ink(out / "heatmap_final.png") > _ink(out / "heatmap_gen_00000.png")
    with np.load(next((out / "checkpoint").glob("archive_g*.npz")), allow_pickle=False) as z:
        assert len(z["index"]) == len(final)
    # an elite made before an upgrade still carries its phenotype: its 12 genes tie like its layout's
    simple = final.layout == "simple"
    if simple.any():
        assert _tied(final.params[simple], list(load_meta().legs)).all()


def test_evolve_log_has_every_generation(reference):
    from mcap.reader import make_reader

    path = reference.out_dir / "evolve.mcap"
    if not path.exists():
        pytest.skip("dyretkit.record.EvolveLogger not available")
    with open(path, "rb") as fh:
        docs = [m for _, _, m in make_reader(fh).iter_messages(
            topics=["/evolve/generation"])]
    assert len(docs) == len(reference.metrics)


def test_robust_runs_label_every_upright_elite_over_all_scenarios(reference):
    snap = reference.archive
    up = ~snap.fallen
    assert up.any()
    if reference.config.eval.robust:
        assert np.all(snap.scenarios[up] == 3)  # screening never lets a one-scenario label in
        assert np.all(snap.fall_rate[up] == 0.0) and np.any(snap.speed_std[up] > 0)
        if reference.config.eval.spread_rule == "divide":  # the spread never zeroes a fitness
            assert np.all(snap.normalized_fitness[up] > 0)
        with np.load(reference.out_dir / "archive.npz") as z:
            assert {"speed_std", "turn_rate_std", "fall_rate", "scenarios"} <= set(z.files)
    else:
        assert np.all(snap.scenarios == 1) and not snap.speed_std.any()


def test_existing_run_directory_is_refused(reference, tiny_path):
    with pytest.raises(UserError, match="already holds a run"):
        run_evolution(load_config(tiny_path), reference.out_dir, workers=1, progress=False)


def test_resume_after_kill_9_ends_with_the_uninterrupted_archive(reference, tiny_path, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "dyretkit.cli", "evolve", "--config", str(tiny_path), "--out", str(out),
           "--workers", "1", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    state = out / "checkpoint" / "state.json"
    deadline = time.monotonic() + 120
    gen = -1
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            gen = json.loads(state.read_text())["generation"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            gen = -1
        if gen >= 2:
            break
        time.sleep(0.005)
    assert proc.poll() is None, f"run ended before it could be killed: {proc.stderr.read().decode()[-500:]}"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert json.loads((out / "run.json").read_text())["complete"] is False
    assert not (out / "archive.npz").exists()

    # the resume in this process: the kill above is what needs a process of its own, and a second one would
    # only import pyribs again (~5 s of CPU)
    from dyretkit.cli import main

    assert main(["evolve", "--resume", str(out), "--workers", "1", "--no-progress"]) == 0
    _assert_same_archive(load_archive(out / "archive.npz"), reference.archive)
    rows = [line.split(",")[:-1] for line in (out / "metrics.csv").read_text().splitlines()]
    ref_rows = [line.split(",")[:-1] for line in (reference.out_dir / "metrics.csv").read_text().splitlines()]
    assert rows == ref_rows  # every generation's metrics, elapsed time aside
    assert json.loads((out / "run.json").read_text())["complete"] is True


def test_dask_gives_the_same_archive_as_local_workers(reference, tiny_path, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = run_evolution(load_config(tiny_path), tmp_path / "dask", dask_address=cluster.scheduler_address,
                            progress=False)
    assert json.loads((tmp_path / "dask" / "run.json").read_text())["backend"].startswith("dask")
    _assert_same_archive(res.archive, reference.archive)
    assert [r["qd_score"] for r in res.metrics] == [r["qd_score"] for r in reference.metrics]


def test_cli_runs_a_config_file_with_a_rerun_recording(tmp_path, capsys):
    from dyretkit.cli import main

    cfg = tmp_path / "mini.yaml"
    cfg.write_text("evals: 4\ninit: 4\nbatch: 4\nstages: [{layout: simple}]\neval: {duration_s: 0.3}\n")
    rrd = tmp_path / "evolve.rrd"
    rc = main(["evolve", "--config", str(cfg), "--out", str(tmp_path / "run"), "--workers", "1", "--seed", "3",
               "--rrd", str(rrd), "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "8 evaluations, generation 1" in out and "cells with a walking gait" in out
    assert json.loads((tmp_path / "run" / "run.json").read_text())["seed"] == 3
    from rerun.chunk import RrdReader

    assert sum(1 for _ in RrdReader(str(rrd)).stream()) > 0


@pytest.mark.parametrize("argv, words", [
    (["--evals", "-5"], "--evals"),
    (["--config", "nope"], "unknown config"),
    (["--resume", "/nonexistent/run"], "no such run directory"),
    (["--workers", "0", "--config", "simple", "--evals", "0", "--init", "1"], "--workers"),
])
def test_cli_bad_arguments_exit_2_with_one_line(argv, words, capsys, tmp_path):
    from dyretkit.cli import main

    argv = [*argv, "--out", str(tmp_path / "x")] if "--resume" not in argv else argv
    assert main(["evolve", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dyret: error:") and words in err and err.count("\n") == 1


def test_resuming_a_finished_run_changes_none_of_its_files(tmp_path, capsys):
    """It rewrote run.json's provenance (command line, commit, back-end, config source, which `export`
    copies into a library) and added an empty evolve.1.mcap, with nothing evolved."""
    from dyretkit.cli import main

    out = tmp_path / "run"
    assert main(["evolve", "--evals", "4", "--init", "2", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main(["evolve", "--resume", str(out), "--workers", "1", "--no-progress"]) == 0
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after.keys() == before.keys() and all(after[k] == before[k] for k in before if k != ".lock")
    capsys.readouterr()


def test_a_finished_run_resumed_with_an_rrd_or_without_its_checkpoint_is_refused_and_left_alone(tmp_path, capsys):
    """With --rrd it wrote nothing and said nothing; without a checkpoint it started over and rewrote the
    finished run's provenance."""
    import shutil

    from dyretkit.cli import main

    out = tmp_path / "run"
    assert main(["evolve", "--evals", "4", "--init", "2", "--workers", "1", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evolve", "--resume", str(out), "--rrd", str(tmp_path / "x.rrd"), "--no-progress"]) == 2
    assert "the run is complete, nothing is evolved to record" in capsys.readouterr().err
    shutil.rmtree(out / "checkpoint")
    before = (out / "run.json").read_bytes()
    assert main(["evolve", "--resume", str(out), "--workers", "1", "--no-progress"]) == 2
    assert "complete but its checkpoint is missing" in capsys.readouterr().err
    assert (out / "run.json").read_bytes() == before
