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
import textwrap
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


# Far beyond any command here on a loaded machine (the first import of the evolution stack compiles
# numba kernels: over 20 s at load 6), so it says "blocked", never "slow"; a FIFO blocks for ever.
HUNG_S = 180


@pytest.fixture
def deadline() -> Iterator[None]:
    """A command that blocks (a FIFO opened for reading waits for a writer) fails the test instead of
    hanging the suite."""
    def hung(*_: object) -> None:
        raise _Hung(f"the command blocked for {HUNG_S} s")

    old = signal.signal(signal.SIGALRM, hung)
    signal.alarm(HUNG_S)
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


# ---------------------------------------------------------------------------------------------- outputs

PRECIOUS = b"precious: the user's own file\n"
OUT_KINDS = ["under-a-file", "proc", "directory", "symlink-loop", "not-ours"]


def hostile_output(tmp: Path, kind: str, suffix: str) -> Path:
    if kind == "under-a-file":
        (tmp / "a-file").write_text("x")
        return tmp / "a-file" / f"out{suffix}"
    if kind == "proc":  # root can write anywhere else: /proc refuses new files even to root
        return Path(f"/proc/1/out{suffix}")
    p = tmp / f"{kind}{suffix}"
    if kind == "directory":
        p.mkdir()
    elif kind == "symlink-loop":
        p.symlink_to(p)
    elif kind == "not-ours":
        p.write_bytes(PRECIOUS)
    return p


OUTPUTS = [
    ("inspect", ["library", "inspect", "dyret-default", "--png", "{O}"], ".png"),
    ("robustness", ["library", "robustness", "dyret-default", "--suite", "smoke", "--limit", "1", "--png", "{O}"],
     ".png"),
    ("estimate", ["estimate", str(BAG), "--png", "{O}"], ".png"),
    ("bench-estimate", ["bench", "estimate", "--seconds", "1", "--scenarios", "nominal", "--png", "{O}"], ".png"),
    ("bench-reach", ["bench", "reach", "--png", "{O}"], ".png"),
    ("replay", ["replay", str(BAG), "--rrd", "{O}"], ".rrd"),
    ("run-rrd", ["run", "--speed", "0.05", "--duration", "0.5", "--quiet", "--rrd", "{O}"], ".rrd"),
    ("run-adaptation", ["run", "--adapt", "--speed", "0.05", "--duration", "0.5", "--quiet", "--adaptation", "{O}"],
     ".json"),
    ("evolve-rrd", ["evolve", "--config", "quick", "--out", "{T}/run", "--rrd", "{O}", "--no-progress"], ".rrd"),
]
OUT_CASES = [pytest.param(*o, k, id=f"{o[0]}-{k}") for o in OUTPUTS for k in OUT_KINDS]


@pytest.mark.parametrize("what,argv,suffix,kind", OUT_CASES)
def test_every_output_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys, what, argv, suffix,
                                                                        kind):
    """Old code, the PNG writers (library inspect/robustness, estimate, bench estimate): a symlink loop was a
    RuntimeError traceback, a file that is no figure (`--png notes.png`) was silently replaced by one, a path
    under a file or in /proc failed after all the work naming a temp file; `run --duration 0.5 --rrd BAD`
    printed its short-run warning before the refusal (two lines)."""
    out = hostile_output(tmp_path, kind, suffix)
    before = sorted(p.name for p in tmp_path.iterdir())
    refused([a.replace("{O}", str(out)).replace("{T}", str(tmp_path)) for a in argv], capsys, str(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "a refused command left a file behind"
    if kind == "not-ours":
        assert out.read_bytes() == PRECIOUS


def test_a_figure_over_the_log_it_is_drawn_from_is_refused(tmp_path, capsys):
    """Old code: `dyret estimate LOG --png LOG` replaced the log with the figure."""
    log = tmp_path / "walk.bag"
    log.write_bytes(BAG.read_bytes())
    refused(["estimate", str(log), "--png", str(log)], capsys, f"{log}: is the log this command reads")
    assert log.read_bytes() == BAG.read_bytes()


def test_a_run_directory_over_its_own_config_file_is_refused(tmp_path, capsys):
    """Old code: `dyret evolve --config D/config.yaml --out D` replaced the user's config (comments and all)
    with the run's resolved copy."""
    cfg = tmp_path / "config.yaml"
    text = (REPO / "sim" / "quick.yaml").read_text() + "# my notes on this config\n"
    cfg.write_text(text)
    refused(["evolve", "--config", str(cfg), "--out", str(tmp_path), "--evals", "8", "--init", "8",
             "--no-progress"], capsys, f"{cfg}: exists and is not this run's config")
    assert cfg.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.yaml"]


def test_a_bench_estimate_figure_of_a_run_shorter_than_a_gait_cycle_is_drawn(tmp_path, capsys):
    """Old code: ValueError (x and y of different lengths) once the whole bench had run: the cycle-mean window
    was wider than the run."""
    png = tmp_path / "short.png"
    assert main(["bench", "estimate", "--seconds", "1", "--scenarios", "nominal", "--png", str(png), "--json"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------ interrupted mid-write

OLD_PNG = b"\x89PNG\r\n\x1a\n the previous figure"
OLD_RRD = b"RRF2 the previous recording"
WRITERS = [
    ("inspect", ["library", "inspect", "dyret-default", "--png", "{O}"], "out.png", OLD_PNG),
    ("estimate", ["estimate", str(BAG), "--png", "{O}"], "out.png", OLD_PNG),
    ("replay", ["replay", str(BAG), "--rrd", "{O}"], "out.rrd", OLD_RRD),
]


def _ctrl_c_when_renamed_onto(target: Path, monkeypatch) -> None:
    """Ctrl-C at the moment a finished output is renamed onto `target` (every other rename goes through)."""
    real = os.replace

    def interrupted(src, dst, *a, **k):
        if Path(dst) == target:
            raise KeyboardInterrupt
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", interrupted)


@pytest.mark.parametrize("what,argv,name,old", WRITERS, ids=[w[0] for w in WRITERS])
def test_ctrl_c_at_the_last_moment_keeps_the_previous_output(tmp_path, capsys, monkeypatch, what, argv, name, old):
    """Ctrl-C as the finished output is renamed into place: exit 130, the previous output byte for byte, and
    no temp file left beside it."""
    out = tmp_path / name
    out.write_bytes(old)
    _ctrl_c_when_renamed_onto(out, monkeypatch)
    assert main([a.replace("{O}", str(out)) for a in argv]) == 130
    assert capsys.readouterr().err.splitlines()[-1] == "dyret: interrupted"
    assert out.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == [name]


def test_a_kill_while_the_adaptation_file_is_saved_keeps_the_previous_one(tmp_path):
    """SIGKILL as `dyret run --adapt` renames its learning over the file it started from: the previous file
    survives whole (and still loads), whatever the new one would have held."""
    f = tmp_path / "robot.json"
    argv = ["run", "--adapt", "--adaptation", str(f), "--speed", "0.05", "--duration", "0.5", "--quiet"]
    code = textwrap.dedent(f"""
        import hashlib, os, signal, sys
        from pathlib import Path
        from dyretkit.cli import main
        assert main({argv!r}) == 0
        print(hashlib.sha256(Path({str(f)!r}).read_bytes()).hexdigest(), flush=True)
        real = os.replace
        def killed(src, dst, *a, **k):
            if Path(dst) == Path({str(f)!r}):
                os.kill(os.getpid(), signal.SIGKILL)
            return real(src, dst, *a, **k)
        os.replace = killed
        sys.exit(main({argv!r}))
    """)
    p = subprocess.run([sys.executable, "-c", code], env=ENV, capture_output=True, text=True, timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    first = p.stdout.split()[-1]
    import hashlib

    assert hashlib.sha256(f.read_bytes()).hexdigest() == first
    assert main(argv[:4] + ["--speed", "0.0", "--duration", "0.1", "--quiet"]) == 0  # it still loads


def test_a_model_is_used_for_its_command_only(tmp_path, capsys):
    """Old code, in one process (a test run, a notebook): `evaluate --model X` after any evaluation was
    answered by the simulation already built (cached by leg lengths only), so a refused model passed
    silently; and the shared robot metadata kept pointing at X for every later command."""
    from dyretkit.robot import load_meta

    own = load_meta().mjcf
    genes = ["evaluate", "--genes", "0.5,0.5,0.5", "--duration", "0.2", "--json"]
    assert main(genes) == 0
    capsys.readouterr()
    bad = tmp_path / "other.xml"
    bad.write_text("<mujoco/>")
    refused([*genes, "--model", str(bad)], capsys, str(bad))
    assert load_meta().mjcf == own
    assert main(genes) == 0


def test_a_can_log_is_renamed_into_place_so_an_interrupted_rerun_keeps_the_previous_one(tmp_path, capsys,
                                                                                       monkeypatch):
    """Old code: python-can's Logger opened --can-log itself, truncating the previous run's log at the start;
    a re-run killed or interrupted midway left a torn log in its place."""
    log = tmp_path / "bus.asc"
    argv = ["run", "--bus", "can", "--emulate", "-i", "virtual", "-c", f"hostile-{os.getpid()}", "--speed", "0.05",
            "--duration", "2", "--quiet", "--can-log", str(log)]
    assert main(argv) == 0
    old = log.read_bytes()
    assert b"Rx" in old
    _ctrl_c_when_renamed_onto(log, monkeypatch)
    capsys.readouterr()
    assert main(argv) == 130
    assert log.read_bytes() == old
    assert [p.name for p in tmp_path.iterdir()] == ["bus.asc"]


@pytest.mark.parametrize("state", ["empty-marker", "other-marker", "another-experiment", "fifo", "deep", "a-dict",
                                   "pgid-text"])
def test_a_crafted_children_file_kills_nothing_and_hangs_nothing(tmp_path, deadline, state):
    """`.children.json` of an experiment directory names the process groups a resume kills (what a SIGKILLed
    experiment left running). Old code: an empty or foreign marker killed every process of any group it
    named (here a stranger's `sleep`); a FIFO blocked the resume; deep nesting, another shape or a pgid that
    is text was a traceback."""
    import json

    from dyretkit.experiment.runner import CHILDREN_FILE, reap_orphans

    out = tmp_path / "exp"
    out.mkdir()
    stranger = subprocess.Popen(["sleep", "60"], start_new_session=True)
    try:
        f = out / CHILDREN_FILE
        docs = {"empty-marker": [{"pgid": stranger.pid, "marker": ""}],
                "other-marker": [{"pgid": stranger.pid, "marker": "sleep"}],
                "another-experiment": [{"pgid": stranger.pid, "marker": f"--out {tmp_path / 'other' / 'runs'}/x"}],
                "a-dict": {"pgid": stranger.pid, "marker": ""}, "pgid-text": [{"pgid": "1e9", "marker": ""}]}
        if state == "fifo":
            os.mkfifo(f)
        elif state == "deep":
            f.write_text("[" * 100_000 + "]" * 100_000)
        else:
            f.write_text(json.dumps(docs[state]))
        assert reap_orphans(out) == 0
        assert stranger.poll() is None, "a process that is no run of this experiment was killed"
    finally:
        stranger.kill()
        stranger.wait()


def test_a_run_s_own_orphan_is_still_reaped(tmp_path):
    """What the file is for: a process of a recorded group whose command line is that run's is killed."""
    import json

    from dyretkit.experiment.runner import CHILDREN_FILE, reap_orphans

    out = tmp_path / "exp"
    out.mkdir()
    run = out / "runs" / "quick-rep01"
    orphan = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "--out", str(run)],
                              start_new_session=True)
    try:
        (out / CHILDREN_FILE).write_text(json.dumps([{"pgid": orphan.pid, "marker": f"--out {run}"}]))
        assert reap_orphans(out) == 1
        assert orphan.wait(timeout=60) == -signal.SIGKILL
        assert not (out / CHILDREN_FILE).exists()
    finally:
        orphan.kill()
        orphan.wait()


@pytest.mark.parametrize("kind", ["fifo", "deep", "binary", "huge", "directory"])
def test_a_hostile_experiment_file_is_one_line(tmp_path, capsys, deadline, kind):
    """experiment.json of an experiment directory being resumed. Old code: a FIFO blocked the resume, 10^5
    brackets were a RecursionError traceback, 200 MB were read whole."""
    out = tmp_path / "exp"
    out.mkdir()
    f = out / "experiment.json"
    if kind == "fifo":
        os.mkfifo(f)
    elif kind == "deep":
        f.write_text("[" * 100_000 + "]" * 100_000)
    elif kind == "binary":
        f.write_bytes(bytes(range(256)) * 16)
    elif kind == "huge":
        with open(f, "wb") as fh:
            fh.truncate(200 * 1024 * 1024)
    else:
        f.mkdir()
    refused(["experiment", "--configs", "quick", "--reps", "1", "--out", str(out), "--no-progress"], capsys, str(f))
    assert sorted(p.name for p in out.iterdir()) == ["experiment.json"]


def test_a_run_json_that_is_a_fifo_or_deep_reads_as_no_state(tmp_path, deadline):
    """The experiment runner's peek at a run's run.json (is it complete, how far): old code blocked on a FIFO
    and raised RecursionError on deep nesting."""
    from dyretkit.experiment.runner import run_state

    run = tmp_path / "run"
    run.mkdir()
    os.mkfifo(run / "run.json")
    assert run_state(run) is None
    (run / "run.json").unlink()
    (run / "run.json").write_text("[" * 100_000 + "]" * 100_000)
    assert run_state(run) is None


def test_a_crafted_evolve_log_is_drawn_or_refused_never_a_traceback(tmp_path, capsys):
    """An MCAP whose first topic is /evolve/generation replays as an evolve log. Old code: a generation
    message that was not our JSON (text, 10^5 brackets, a field missing) escaped `main` as a traceback."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    string = store.types["std_msgs/msg/String"]
    log = tmp_path / "crafted"
    with Writer(log, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/evolve/generation", "std_msgs/msg/String", typestore=store)
        for i, data in enumerate(["not json", "[" * 100_000 + "]" * 100_000, '{"gen": 1}', '["a list"]']):
            w.write(c, (i + 1) * 10**9, store.serialize_cdr(string(data=data), "std_msgs/msg/String"))
    mcap = next(log.glob("*.mcap"))
    rc = main(["replay", str(mcap), "--rrd", str(tmp_path / "out.rrd")])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and err[0] == f"dyret: error: {mcap}: an evolve log with no generation in it", (rc, err)
    assert not (tmp_path / "out.rrd").exists()


@pytest.mark.parametrize("flag", ["--adaptation", "--rrd", "--log-dir", "--log", "--can-log"])
def test_nothing_a_run_writes_lands_inside_the_library_it_walks(tmp_path, capsys, flag):
    """Old code: `dyret run --adapt --adaptation LIB/robot.json` (or an --rrd, a log, a CAN log there) wrote
    an untracked file into the library, and every later command refused the library."""
    import shutil

    lib = tmp_path / "dyret-default" / "3.0.0"
    shutil.copytree(REPO / "primitives" / "dyret-default" / "3.0.0", lib)
    before = sorted(p.name for p in lib.iterdir())
    out = {"--adaptation": lib / "robot.json", "--rrd": lib / "walk.rrd", "--log-dir": lib / "log",
           "--log": lib, "--can-log": lib / "bus.asc"}[flag]
    extra = {"--adaptation": ["--adapt"], "--can-log": ["--bus", "can", "--emulate", "-i", "virtual", "-c",
                                                        f"inside-{os.getpid()}"]}.get(flag, [])
    refused(["run", "--library", str(lib), *extra, flag, str(out), "--speed", "0.05", "--duration", "2",
             "--quiet"], capsys, f"{out}: never write inside the library directory")
    assert sorted(p.name for p in lib.iterdir()) == before
    assert main(["library", "validate", str(lib)]) == 0


def test_a_bench_estimate_figure_inside_the_library_is_refused(tmp_path, capsys):
    """Old code: `dyret bench estimate --library LIB --png LIB/x.png` left an untracked file in the library."""
    import shutil

    lib = tmp_path / "dyret-default" / "3.0.0"
    shutil.copytree(REPO / "primitives" / "dyret-default" / "3.0.0", lib)
    png = lib / "estimate.png"
    refused(["bench", "estimate", "--library", str(lib), "--seconds", "1", "--scenarios", "nominal", "--png",
             str(png)], capsys, f"{png}: never write inside the library directory")
    assert not png.exists()


def test_a_can_log_over_the_script_it_plays_is_refused(tmp_path, capsys):
    """Old code: `dyret run --script walk.log --can-log walk.log` (a YAML script may have any name) replaced
    the script with the CAN traffic."""
    script = tmp_path / "walk.log"
    script.write_text("- {t: 0, speed: 0.05}\n")
    refused(["run", "--script", str(script), "--bus", "can", "--emulate", "-i", "virtual", "-c",
             f"over-{os.getpid()}", "--can-log", str(script), "--duration", "2", "--quiet"], capsys,
            f"{script}: is the log this command reads or writes")
    assert script.read_text() == "- {t: 0, speed: 0.05}\n"
