"""`dyret run` ends in exit 130 whenever an operator's or a launcher's SIGINT/SIGTERM reaches it while it runs,
up to the moment it returns its exit code. The handlers went back to Python's defaults as soon as the report
was printed, while the exit status was still being worked out and the adaptation file's lock was released:
a SIGTERM there killed the process, exit -15, after a run that had ramped to rest and saved. Real
subprocesses, the signal sent by the process to itself at the point under test (as the kernel delivers one)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# the child: `dyret run`, with the signal sent at the start of `where` (module, attribute)
CHILD = """
import importlib, os, signal, sys
module, attr, sig = sys.argv[1], sys.argv[2], getattr(signal, sys.argv[3])
owner = importlib.import_module(module)
if "." in attr:
    owner, attr = getattr(owner, attr.split(".")[0]), attr.split(".")[1]
real = getattr(owner, attr)
def late(*a, **kw):
    os.kill(os.getpid(), sig)
    return real(*a, **kw)
setattr(owner, attr, late)
from dyretkit.cli import main
sys.exit(main(sys.argv[4:]))
"""


def _run(where: str, sig: str, *argv: str) -> subprocess.CompletedProcess:
    module, attr = where.rsplit(":", 1)
    return subprocess.run([sys.executable, "-c", CHILD, module, attr, sig, "run", "--speed", "0.05", "--duration",
                           "2.5", "--quiet", *argv], cwd=ROOT, text=True, capture_output=True, timeout=300)


@pytest.mark.parametrize("where", ["dyretkit.runtime.cli:_exit_status",
                                   "dyretkit.runtime.adaptation:Adaptation.unlock"])
def test_a_sigterm_after_the_report_still_exits_130_saying_so(where, tmp_path):
    """SIGTERM while the exit status is worked out, and while the adaptation file's lock is let go (the
    last thing the run does): exit 130 and the one line, as for a signal during the walk."""
    f = tmp_path / "robot.json"
    p = _run(where, "SIGTERM", "--adapt", "--adaptation", str(f))
    assert p.returncode == 130, (p.returncode, p.stderr[-2000:])
    assert re.search(r"^dyret: interrupted by SIGTERM at 2\.50 s: ramped to rest and disarmed, learning saved to "
                     + re.escape(str(f)) + "$", p.stderr, re.M), p.stderr
    assert "Traceback" not in p.stderr and "final state:" in p.stdout
    assert f.exists()


def test_a_sigterm_before_the_bus_opens_exits_130_with_nothing_armed(tmp_path):
    """A launcher stopping the run as it starts (the outputs checked, no bus yet): exit 130, one line, the
    bus never opened and the adaptation file never written. The handlers came only once the bus was open."""
    f = tmp_path / "robot.json"
    p = _run("dyretkit.runtime.cli:check_outputs", "SIGTERM", "--adapt", "--adaptation", str(f))
    assert p.returncode == 130, (p.returncode, p.stderr[-2000:])
    assert p.stderr == "dyret: interrupted\n" and p.stdout == ""
    assert not f.exists()


def test_a_sigterm_as_the_bus_opens_arms_nothing(tmp_path):
    """A launcher's SIGTERM while the bus opened (on CAN, waiting for the firmware's heartbeat): the run
    armed the robot anyway, then disarmed it where it stood ("still arming"). Now nothing is armed."""
    p = _run("dyretkit.bus.loopback:LoopbackBus.open", "SIGTERM", "--json")
    assert p.returncode == 130, (p.returncode, p.stderr[-2000:])
    assert p.stderr.strip().splitlines()[-1] == "dyret: interrupted by SIGTERM at 0.00 s: never armed", p.stderr
    report = json.loads(p.stdout)
    assert report["final_state"] == "disarmed" and report["events"].get("state", 0) == 0, report["events"]
