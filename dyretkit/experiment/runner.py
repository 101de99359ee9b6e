"""Run every configuration x repetition of an experiment, resumably, then analyse (docs/reproduction.md).

Parallelism: several runs at a time, each in its own process. On this kind of machine (a few cores) a run per
core with in-process evaluation (workers=1) keeps every core busy: one run's MAP-Elites bookkeeping and
generation barrier (a batch waits for its slowest slice, and falls make slices uneven) overlap with the other
runs' physics, and no pickling crosses process boundaries. With `--dask` the cluster does the physics and runs go
one at a time by default (raise --jobs to keep a large cluster fed).

Resume: a run whose run.json says `complete: true` is skipped; any other run that left a run directory resumes
through `run_evolution(..., resume=True)`. Killing `dyret experiment` (even with SIGKILL) kills its runs too
(PR_SET_PDEATHSIG), and a later invocation reaps any evaluator worker a killed run left behind.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import NoReturn, TextIO

from tqdm import tqdm

from dyretkit.errors import UserError
from dyretkit.experiment.design import Experiment, RunSpec
from dyretkit.fsutil import atomic_write_text
from dyretkit.procutil import die_with_parent
from dyretkit.userdata import read_json

CHILDREN_FILE = ".children.json"  # process groups of the runs in flight (to reap after a SIGKILL)
_POLL_S = 1.0
_GRACE_S = 10.0


def run_state(run_dir: Path) -> dict | None:
    """run.json of a run directory, or None if it has none yet (or it is mid-write)."""
    try:
        doc = read_json(run_dir / "run.json", "run.json")
    except UserError:
        return None
    return doc if isinstance(doc, dict) else None


def evals_done(run_dir: Path) -> int:
    """Evaluations a run has finished, from the last row of its metrics.csv (written every generation;
    run.json only at checkpoints)."""
    try:
        with open(run_dir / "metrics.csv") as fh:
            rows = list(csv.DictReader(fh))
        return int(float(rows[-1]["evals"])) if rows else 0
    except (OSError, KeyError, ValueError, IndexError):
        return 0


def is_complete(run_dir: Path) -> bool:
    """Whether the run in `run_dir` finished (its run.json says so): complete runs are never run again."""
    state = run_state(run_dir)
    return bool(state and state.get("complete") is True)


def _die_with_parent() -> None:  # runs in the child between fork and exec
    die_with_parent(signal.SIGKILL)  # not Linux: a SIGKILLed experiment then leaves its runs to finish alone


def _proc_group_members(pgid: int, marker: str) -> list[int]:
    """Live processes in process group `pgid` whose command line contains `marker` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            if int(fields[2]) != pgid:
                continue
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, ValueError, IndexError):
            continue
        if marker in cmd:
            found.append(int(entry.name))
    return found


def _recorded_groups(out: Path) -> list[tuple[int, str]]:
    """The (process group, marker) pairs of CHILDREN_FILE that can only name this experiment's own runs. The
    file sits in a directory anyone may have handed us: an empty marker matched every process of the group
    (`[{"pgid": <your shell's>, "marker": ""}]` killed the shell), and a FIFO, deep nesting or another shape
    hung or crashed the resume. Whatever does not fit is ignored: nothing is killed for it."""
    try:
        doc = read_json(out / CHILDREN_FILE, "experiment state", max_bytes=1024 * 1024)
    except UserError:
        return []
    prefixes = tuple(f"--out {d / 'runs'}/" for d in {out, out.resolve()})
    found = []
    for item in doc if isinstance(doc, list) else []:
        pgid, marker = (item.get("pgid"), item.get("marker")) if isinstance(item, dict) else (None, None)
        if type(pgid) is int and 1 < pgid < 2**31 and isinstance(marker, str) and any(
                marker.startswith(p) and marker[len(p):] and "/" not in marker[len(p):] for p in prefixes):
            found.append((pgid, marker))
    return found


def reap_orphans(out: Path) -> int:
    """Kill what runs of a SIGKILLed experiment left behind (evaluator workers lose their parent, not their
    work queue). Only processes of a recorded process group whose command line is that run's child command."""
    path = out / CHILDREN_FILE
    killed = 0
    for pgid, marker in _recorded_groups(out):
        for pid in _proc_group_members(pgid, marker):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
                killed += 1
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
    return killed


def _raise_interrupt(signum: int, frame: FrameType | None) -> NoReturn:
    raise KeyboardInterrupt


@dataclass
class _Running:
    spec: RunSpec
    proc: subprocess.Popen[bytes]
    log: TextIO  # the run's log file, closed when the run ends


class Runner:
    """Runs an experiment's runs as evolve child processes, a few at a time, resuming the unfinished
    ones: each run is an ordinary run directory, so a killed experiment loses at most the runs in flight."""

    def __init__(self, exp: Experiment, out: Path, budgets: dict[str, int], jobs: int | None = None,
                 workers: int | None = None, dask_address: str | None = None, progress: bool = True):
        self.exp, self.out = exp, Path(out)
        self.budgets = budgets  # run name -> total evaluations (init + evals): the progress bar's total
        ncpu = os.cpu_count() or 1
        self.dask = dask_address
        self.jobs = max(1, jobs if jobs is not None else (1 if dask_address else ncpu))
        self.workers = max(1, workers if workers is not None else max(1, ncpu // self.jobs))
        self.progress = progress
        self.failed: dict[str, int] = {}

    def run_dir(self, spec: RunSpec) -> Path:
        """Where a run's directory is under the experiment's output."""
        return self.out / "runs" / spec.name

    def _command(self, spec: RunSpec) -> list[str]:
        d = self.run_dir(spec)
        cmd = [sys.executable, "-m", "dyretkit.experiment.child", "--config", spec.config, "--out", str(d),
               "--seed", str(spec.seed), "--snapshot-every", str(self.exp.snapshot_every),
               "--workers", str(self.workers)]
        if self.exp.evals is not None:
            cmd += ["--evals", str(self.exp.evals)]
        if self.exp.init is not None:
            cmd += ["--init", str(self.exp.init)]
        if self.dask:
            cmd += ["--dask", self.dask]
        if run_state(d) is not None or (d / "checkpoint").exists():
            cmd.append("--resume")
        return cmd

    def _start(self, spec: RunSpec) -> _Running:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        log = open(logs / f"{spec.name}.log", "a")  # noqa: SIM115 (closed when the run ends)
        cmd = self._command(spec)
        log.write(f"$ {shlex.join(cmd)}\n")
        log.flush()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, preexec_fn=_die_with_parent)
        return _Running(spec, proc, log)

    def _record_children(self, running: list[_Running]) -> None:
        atomic_write_text(self.out / CHILDREN_FILE, json.dumps(
            [{"pgid": r.proc.pid, "marker": f"--out {self.run_dir(r.spec)}"} for r in running]))

    def _done_evals(self, specs: list[RunSpec]) -> int:
        total = 0
        for s in specs:
            d = self.run_dir(s)
            total += self.budgets[s.name] if is_complete(d) else min(evals_done(d), self.budgets[s.name])
        return total

    def run(self) -> None:
        """Run every incomplete run, a few at a time, repetition-major (a run cut short leaves every
        configuration with as many runs), until all are complete; Ctrl-C or SIGTERM stops the children so
        each can be resumed."""
        specs = self.exp.runs()
        # repetition-major: a run cut short still leaves every configuration with the same number of runs
        order = sorted(specs, key=lambda s: (s.rep, self.exp.configs.index(s.config)))
        pending = [s for s in order if not is_complete(self.run_dir(s))]
        running: list[_Running] = []
        # SIGTERM (a scheduler's stop, `kill`) stops the runs as Ctrl-C does, instead of orphaning them
        old_term = None
        if threading.current_thread() is threading.main_thread():
            old_term = signal.signal(signal.SIGTERM, _raise_interrupt)
        tqdm.monitor_interval = 0  # no monitor thread: children are forked from this process
        bar = tqdm(total=sum(self.budgets.values()), unit="eval", desc="experiment", disable=not self.progress,
                   dynamic_ncols=True)
        bar.update(self._done_evals(specs))
        try:
            while pending or running:
                while pending and len(running) < self.jobs:
                    running.append(self._start(pending.pop(0)))
                    self._record_children(running)
                time.sleep(_POLL_S)
                for r in [r for r in running if r.proc.poll() is not None]:
                    running.remove(r)
                    r.log.close()
                    if r.proc.returncode != 0 or not is_complete(self.run_dir(r.spec)):
                        self.failed[r.spec.name] = r.proc.returncode
                    self._record_children(running)
                bar.n = self._done_evals(specs)
                bar.set_postfix_str(f"running {','.join(r.spec.name for r in running) or '-'}; "
                                    f"failed {len(self.failed)}", refresh=False)
                bar.refresh()
        except BaseException:
            self._stop(running)
            raise
        finally:
            bar.close()
            if old_term is not None:
                signal.signal(signal.SIGTERM, old_term)
        with contextlib.suppress(FileNotFoundError):
            (self.out / CHILDREN_FILE).unlink()

    def _stop(self, running: list[_Running]) -> None:
        """Ctrl-C / SIGTERM: SIGINT to every run's process group (run and workers) once a second, SIGKILL to the
        group after a grace period. Repeated because a KeyboardInterrupt that lands in a weakref callback or a
        destructor is swallowed; SIGKILL is safe, runs resume from their last atomic checkpoint."""
        deadline = time.monotonic() + _GRACE_S
        alive = list(running)
        while alive and time.monotonic() < deadline:
            for r in alive:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(r.proc.pid, signal.SIGINT)
            end = time.monotonic() + 1.0
            while alive and time.monotonic() < end:
                alive = [r for r in alive if r.proc.poll() is None]
                time.sleep(0.05)
        for r in running:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(r.proc.pid, signal.SIGKILL)  # the run if it is still there, and any worker left
            r.proc.wait()
            r.log.close()
