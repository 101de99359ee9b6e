"""Process utilities several stages need: the commit a result came from, and children that die with
their parent. One definition each (issue 14: both were copied)."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
try:  # loaded at import, not between fork and exec (nothing may allocate there)
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):
    _PRCTL = None


def git_commit(repo: Path | None = None) -> str | None:
    """The checked-out commit of `repo` (default: the checkout dyretkit runs from), recorded in run and
    library manifests so a result names the code that made it; None outside a git checkout (a wheel)."""
    repo = repo or _REPO
    try:
        out = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and len(sha) == 40 else None


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """Ask Linux to send this process `sig` when its parent dies (PR_SET_PDEATHSIG), so a worker or a
    child run cannot outlive a parent killed with SIGKILL. Safe as a `preexec_fn` (no allocation); a
    no-op where prctl does not exist."""
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, int(sig))


MAX_WORKERS = 256  # local simulation processes: past the cores they only queue, and each holds a MuJoCo model


def worker_count(workers: int | None) -> int:
    """The processes a caller's `workers` means, one rule for every command and the evaluator: None or 0 =
    every core the machine reports (one where it cannot tell), any other number that many (at least one,
    at most MAX_WORKERS: `--workers 100000` would try to fork 100 000 simulators)."""
    if not workers:  # every core, up to the cap (a 384-core machine is not refused for a flag not given)
        return max(1, min(os.cpu_count() or 1, MAX_WORKERS))
    if workers > MAX_WORKERS:
        from dyretkit.errors import UserError

        raise UserError(f"--workers {workers}: at most {MAX_WORKERS} worker processes "
                        f"(this machine has {os.cpu_count() or 1} cores)")
    return max(1, workers)


def stop_process(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    """Terminate a child and reap it, killing it if it does not go within `timeout_s`: a benchmark's helper
    process never outlives the benchmark, whatever it was doing."""
    proc.terminate()
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
