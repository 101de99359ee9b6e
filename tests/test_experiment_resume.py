"""`dyret experiment` killed with SIGKILL mid-run, then resumed with the same command: complete runs are
skipped untouched, the interrupted run continues from its checkpoint and ends as an uninterrupted run would."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dyretkit.evolve import load_config, run_evolution
from dyretkit.evolve.rundir import load_archive

TINY = """name: {name}
evals: 40
init: 10
batch: 10
stages:
  - {{layout: {layout}}}
checkpoint_every: 1
eval: {{duration_s: 1.0}}
"""
# 1 s walks: what is resumed is the archive and the RNG, whatever a walk's length; the kill below waits for a
# checkpoint and the run still has four generations (~40 walks) to go, so it cannot finish between two polls


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False


def _state(run_dir: Path) -> dict | None:
    try:
        return json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        return None


def test_resume_after_sigkill(tmp_path):
    for layout in ("simple", "complex"):
        (tmp_path / f"t{layout}.yaml").write_text(TINY.format(name=f"t{layout}", layout=layout))
    out = tmp_path / "exp"
    cmd = [sys.executable, "-m", "dyretkit.cli", "experiment", "--configs", "tsimple.yaml,tcomplex.yaml",
           "--reps", "2", "--out", str(out), "--jobs", "2", "--workers", "1", "--no-progress"]
    runs = [out / "runs" / n for n in ("tsimple-rep01", "tcomplex-rep01", "tsimple-rep02", "tcomplex-rep02")]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    children: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                children = [c["pgid"] for c in json.loads((out / ".children.json").read_text())]
            states = [_state(r) for r in runs[:2]]
            if any(s and not s["complete"] and s["generation"] >= 0 for s in states):
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.stdout.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        # its runs die with it (PR_SET_PDEATHSIG) instead of running on unsupervised
        end = time.monotonic() + 30
        while any(_alive(c) for c in children) and time.monotonic() < end:
            time.sleep(0.1)
        assert children and not any(_alive(c) for c in children)
    finally:
        for pgid in [proc.pid, *children]:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, signal.SIGKILL)

    states = {r.name: _state(r) for r in runs}
    interrupted = [r for r in runs if states[r.name] and not states[r.name]["complete"]]
    finished = [r for r in runs if states[r.name] and states[r.name]["complete"]]
    assert interrupted, states
    assert states["tsimple-rep02"] is None and states["tcomplex-rep02"] is None  # not started yet
    assert not (out / "results.csv").exists()
    untouched = {r.name: (r / "archive.npz").stat().st_mtime_ns for r in finished}

    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert all(_state(r)["complete"] for r in runs)
    for name, mtime in untouched.items():
        assert (out / "runs" / name / "archive.npz").stat().st_mtime_ns == mtime  # skipped, not re-run
    exp = json.loads((out / "experiment.json").read_text())
    assert len(exp["command_lines"]) == 2
    assert (out / "results.csv").is_file() and (out / "figures" / "fig4_metrics.png").is_file()

    # the interrupted run, resumed, equals the same run done in one go
    r = interrupted[0]
    spec = next(s for s in exp["runs"] if s["name"] == r.name)
    gens = [line.split(",")[0] for line in (r / "metrics.csv").read_text().splitlines()[1:]]
    assert gens == ["0", "1", "2", "3", "4"]
    cfg = load_config(tmp_path / spec["config"], seed=spec["seed"])
    fresh = run_evolution(cfg, tmp_path / "fresh", workers=1, progress=False, snapshot_every=1)
    resumed = load_archive(r / "archive.npz")
    np.testing.assert_array_equal(resumed.index, fresh.archive.index)
    np.testing.assert_array_equal(resumed.fitness, fresh.archive.fitness)
