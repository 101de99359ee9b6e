"""dyretkit.procutil.stop_process: a benchmark's helper process never outlives it."""

from __future__ import annotations

import subprocess
import sys

from dyretkit.procutil import stop_process


def _child(code: str) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
    assert proc.stdout is not None and proc.stdout.readline() == b"up\n"  # its handlers are in place
    return proc


def test_a_child_that_obeys_terminate_is_reaped():
    proc = _child("import time; print('up', flush=True); time.sleep(60)")
    stop_process(proc, timeout_s=10.0)
    assert proc.returncode is not None and proc.returncode < 0  # ended by the signal, and reaped


def test_a_child_that_ignores_terminate_is_killed():
    proc = _child("import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); "
                  "time.sleep(60)")
    stop_process(proc, timeout_s=0.5)
    assert proc.returncode == -9
