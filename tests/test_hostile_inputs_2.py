"""A hostile pass over every `dyret` command that reads or writes a user's file (test_hardening_inputs.py has
the first; this one is the sweep): each input file given as empty, binary, NUL, non-UTF-8, cut in half,
200 MB (sparse), 10^5 deep, an alias bomb, a Python tag, a key twice, a directory, a FIFO, a symlink loop or a
path under a file; each output as a place that cannot be written, a file that is not ours, or an input. The
expected answer is always the same: exit 2, one `dyret: error:` line naming the file, no traceback, no hang,
nothing written and nothing lost. Run in-process through `main`; the two that crashed or hung a process on
the old code run in a subprocess."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dyretkit.cli import main

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
BAG = REPO / "docs" / "data" / "dyret-sim.bag"
BOMB = "".join([
    'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]\n',
    *(f"{n}: &{n} [{', '.join(['*' + p] * 9)}]\n" for p, n in zip("abcdef", "bcdefg", strict=True)),
])
TOKEN = "operator " + "t" * 32 + "\n"


class _Hung(Exception):
    pass


@pytest.fixture
def deadline() -> Iterator[None]:
    """A command that blocks (a FIFO opened for reading waits for a writer) fails the test instead of
    hanging the suite."""
    def hung(*_: object) -> None:
        raise _Hung("the command blocked for 20 s")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(20)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def refused(argv: list[str], capsys, name: str) -> str:
    """`dyret argv` in this process: exit 2 and exactly one `dyret: error:` line on stderr naming `name`."""
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("dyret: error: "), (rc, err[-2000:])
    assert name in lines[0], lines[0]
    return lines[0]


# ----------------------------------------------------------------------------------------------- inputs

KINDS = ["empty", "binary", "nul", "latin1", "half", "huge", "deep", "bomb", "python-tag", "twice", "directory",
         "fifo", "symlink-loop", "under-a-file"]


def hostile(tmp: Path, kind: str, suffix: str, valid: bytes) -> Path:
    """A file (or a name) of `kind` in `tmp`."""
    p = tmp / f"{kind}{suffix}"
    contents = {
        "empty": b"", "binary": bytes(range(256)) * 16, "nul": b"\x00" * 1000, "latin1": b"name: caf\xe9\n",
        "half": valid[: len(valid) // 2], "deep": b"[" * 100_000 + b"]" * 100_000, "bomb": BOMB.encode(),
        "python-tag": b"!!python/object/apply:os.system ['echo owned']\n", "twice": b"name: a\nname: b\n",
    }
    if kind in contents:
        p.write_bytes(contents[kind])
        p.chmod(0o600)  # a token file must be its owner's, or that is what is refused
    elif kind == "huge":
        with open(p, "wb") as fh:  # 200 MB that take no disk
            fh.truncate(200 * 1024 * 1024)
    elif kind == "directory":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p, 0o600)
    elif kind == "symlink-loop":
        p.symlink_to(p)
    elif kind == "under-a-file":
        (tmp / "a-file").write_text("x")
        p = tmp / "a-file" / f"x{suffix}"
    return p


# (what, argv with {F} for the file, suffix, a valid file for "half")
INPUTS = [
    ("script", ["run", "--script", "{F}", "--duration", "2", "--quiet"], ".yaml", REPO / "sim/scripts/demo.yaml"),
    ("scenario", ["run", "--scenario", "{F}", "--speed", "0.05", "--duration", "2", "--quiet"], ".yaml",
     REPO / "sim/scenarios/payload.yaml"),
    ("suite", ["library", "robustness", "dyret-default", "--suite", "{F}", "--limit", "1"], ".yaml",
     REPO / "sim/suites/smoke.yaml"),
    ("config", ["evolve", "--config", "{F}", "--out", "{T}/run", "--no-progress"], ".yaml", REPO / "sim/quick.yaml"),
    ("experiment", ["experiment", "--configs", "{F}", "--reps", "1", "--evals", "0", "--out", "{T}/exp",
                    "--no-progress"], ".yaml", REPO / "sim/quick.yaml"),
    ("adaptation", ["run", "--adapt", "--adaptation", "{F}", "--speed", "0.05", "--duration", "2", "--quiet"],
     ".json", None),
    ("replay", ["replay", "{F}", "--rrd", "{T}/out.rrd"], ".bag", BAG),
    ("estimate", ["estimate", "{F}"], ".bag", BAG),
    ("can-log", ["can", "inspect", "{F}"], ".blf", None),
    ("can-text", ["can", "inspect", "{F}"], ".asc", None),
    ("token-file", ["serve", "--token-file", "{F}", "--no-zenoh"], ".txt", None),
    ("model", ["evaluate", "--genes", "0.5,0.5,0.5", "--duration", "0.2", "--model", "{F}"], ".xml", None),
]
ACCEPTED = {  # rightly not refused: a file the command creates, or what a log cut short still holds
    ("adaptation", "under-a-file"), ("replay", "half"), ("estimate", "half"),
}
CASES = [pytest.param(*i, k, id=f"{i[0]}-{k}") for i in INPUTS for k in KINDS if (i[0], k) not in ACCEPTED]


@pytest.mark.parametrize("what,argv,suffix,valid,kind", CASES)
def test_every_hostile_input_is_one_line(tmp_path, capsys, deadline, what, argv, suffix, valid, kind):
    """Old code: `estimate FIFO` and `serve --token-file FIFO` blocked forever (the bag sniffer and the token
    reader opened it), `can inspect` of a .blf that is no BLF was a BLFParseError traceback, and a text CAN
    log with no frame in it (empty, NUL, anything) was `total 0`, exit 0."""
    src = hostile(tmp_path, kind, suffix, valid.read_bytes() if valid is not None else TOKEN.encode())
    before = sorted(p.name for p in tmp_path.iterdir())
    line = refused([a.replace("{F}", str(src)).replace("{T}", str(tmp_path)) for a in argv], capsys, src.name)
    assert "Traceback" not in line
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "a refused command left a file behind"


def test_a_deep_zenoh_config_is_refused_before_zenoh_parses_it(tmp_path):
    """Old code: zenoh's parser recursed through 10^5 brackets and the process died of SIGSEGV (exit 139),
    no message; a subprocess, so that the old code fails this test rather than killing the suite."""
    cfg = tmp_path / "deep.json5"
    cfg.write_text("{ transport: " + "[" * 100_000 + "]" * 100_000 + " }")
    p = subprocess.run([sys.executable, "-m", "dyretkit.cli", "serve", "--zenoh-config", str(cfg)], env=ENV,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert p.stderr.splitlines() == [f"dyret: error: --zenoh-config {cfg}: refused at line 1: nested deeper than "
                                     "50 levels"]
