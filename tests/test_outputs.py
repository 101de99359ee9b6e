"""Outputs that would destroy something are refused before any work (a hostile pass): the log being
replayed, an earlier run's log under an --rrd name, a place nothing can be written to."""

from __future__ import annotations

import os

import pytest

from dyretkit.cli import main


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("log") / "lg"
    assert main(["run", "--quiet", "--speed", "0.1", "--duration", "1", "--log-dir", str(d)]) == 0
    return d / "run.mcap"


def _refused(capsys, argv, words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


def test_replay_never_writes_over_the_log_it_reads(run_log, capsys):
    """`replay LOG --rrd LOG` replaced the run log with its own recording, silently."""
    before = run_log.read_bytes()
    _refused(capsys, ["replay", str(run_log), "--rrd", str(run_log)], "is the log this command reads or writes")
    _refused(capsys, ["replay", str(run_log.parent), "--rrd", str(run_log)], "is the log this command reads or writes")
    assert run_log.read_bytes() == before


def test_an_rrd_over_a_file_that_is_not_a_recording_is_refused_and_a_recording_is_replaced(run_log, tmp_path, capsys):
    before = run_log.read_bytes()
    _refused(capsys, ["run", "--quiet", "--speed", "0.1", "--duration", "1", "--log-dir", str(tmp_path / "new"),
                      "--rrd", str(run_log)], "exists and is not a Rerun recording")
    assert run_log.read_bytes() == before and not (tmp_path / "new").exists()
    out = tmp_path / "out.rrd"
    for _ in range(2):  # a re-replay replaces its own recording, as a user re-running expects
        assert main(["replay", str(run_log), "--rrd", str(out)]) == 0
    assert out.read_bytes()[:3] == b"RRF"
    capsys.readouterr()


def test_an_unwritable_rrd_is_refused_before_the_run_and_leaves_no_log(tmp_path, capsys):
    """It was blamed on run.mcap, after a torn run.mcap had been written (the next run then refused the
    directory as holding a log)."""
    log = tmp_path / "lg"
    _refused(capsys, ["run", "--quiet", "--speed", "0.1", "--duration", "1", "--log-dir", str(log),
                      "--rrd", "/proc/x.rrd"], "/proc/x.rrd: cannot write the Rerun recording there")
    assert not log.exists()


def test_evolve_refuses_an_rrd_over_its_own_log_before_evaluating(tmp_path, capsys):
    out = tmp_path / "ev"
    keep = tmp_path / "notes.txt"
    keep.write_text("mine")
    _refused(capsys, ["evolve", "--evals", "0", "--init", "1", "--out", str(out), "--rrd", str(keep),
                      "--no-progress"], "exists and is not a Rerun recording")
    assert keep.read_text() == "mine" and not (out / "archive.npz").exists()


def test_a_zero_filled_tail_ends_the_replay_as_a_torn_log_not_hours_later(run_log, tmp_path, capsys):
    """The MCAP library skips records it does not know, and zeros read as empty ones, nine bytes at a
    time (50 GB: hours). Opcode 0 is never valid: the log is read up to it, as a torn one."""
    from dyretkit.record.reader import LogReader

    log = tmp_path / "tail.mcap"
    log.write_bytes(run_log.read_bytes()[:-200])  # a real log cut before its footer ...
    with open(log, "r+b") as fh:  # ... and a sparse gigabyte of zeros after it
        fh.truncate(log.stat().st_size + 2 ** 30)
    reader = LogReader(log)
    n = sum(1 for _ in reader.entries())
    assert reader.truncated and not reader.complete and n > 10
    assert reader.bytes_read < 2 ** 20  # stopped at the zeros, not at the end of the file
    out = tmp_path / "tail.rrd"
    assert main(["replay", str(log), "--rrd", str(out)]) == 0
    assert "log ends without a footer" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["run", "--speed", "0.1", "--duration", "1e308"], "--duration: at most 1e+06 s"),  # was a traceback
    (["run", "--script", "sim/scripts/demo.yaml", "--duration", "1e308"], "--duration: at most"),
    (["run", "--speed", "0.1", "--duration", "2e6"], "--duration: at most"),  # ran "forever"
    (["can", "emulator", "--duration", "1e308"], "--duration: at most"),  # crashed its thread, exit 0
    (["bench", "runtime", "--seconds", "nan"], "--seconds: must be a positive number"),  # was a traceback
    (["bench", "runtime", "--can", "--seconds", "-1"], "--seconds: must be a positive number"),  # walked 0 ticks
    (["bench", "estimate", "--seconds", "nan"], "--seconds: must be a positive number"),  # was a traceback
    (["bench", "record", "--seconds", "nan"], "--seconds: must be a positive number"),  # was a traceback
    (["bench", "serve", "--seconds", "nan"], "--seconds: must be a positive number"),  # was a traceback
    (["library", "validate", "dyret-default", "--resimulate", "1", "--tolerance", "nan"],
     "--tolerance: must be a finite number >= 0"),  # blamed the library: "differ ... by more than nan"
    (["can", "emulator", "--rate", "1e9", "--duration", "1"], "--rate: at most 10000 Hz"),
    (["can", "emulator", "-i", "udp_multicast", "-c", "239.0.0.1:70000", "--duration", "1"],
     "cannot open CAN interface 'udp_multicast'"),  # and python-can's "not properly shut down" line
    (["run", "--bus", "can", "--emulate", "-i", "udp_multicast", "-c", "239.0.0.1:70000", "--speed", "0.1",
      "--duration", "1", "--quiet"], "cannot open CAN interface 'udp_multicast'"),
    (["evolve", "--evals", "0", "--init", "1", "--dask", "notanaddress", "--no-progress"],
     "--dask notanaddress: not a scheduler address"),  # hung 20 s at exit, then a traceback
])
def test_values_a_command_cannot_hold_are_one_line_refusals(tmp_path, capsys, monkeypatch, argv, words):
    import os

    monkeypatch.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if argv[0] == "evolve":
        argv = [*argv, "--out", str(tmp_path / "ev")]
    _refused(capsys, argv, words)


def test_export_reads_run_json_strictly(tmp_path, capsys):
    """A key twice or a NaN literal in run.json is not a file `dyret evolve` wrote."""
    from library_support import make_run_dir

    run = make_run_dir(tmp_path / "run")
    text = (run / "run.json").read_text()
    for bad, words in ((text.replace('"seed": ', '"seed": 1, "seed": ', 1), "duplicate key 'seed'"),
                       (text.replace('"evals": ', '"x": NaN, "evals": ', 1), "NaN is not allowed")):
        (run / "run.json").write_text(bad)
        _refused(capsys, ["export", str(run), "--name", "t", "--version", "1.0.0", "--out", str(tmp_path / "libs")],
                 words)
        assert not (tmp_path / "libs").exists()


def test_an_empty_version_is_refused_as_a_version_not_as_an_existing_folder(tmp_path, capsys):
    """`--version ''` made the path of the name's own folder, which exists: "version  already exists"."""
    (tmp_path / "libs" / "t").mkdir(parents=True)
    _refused(capsys, ["export", str(tmp_path / "none"), "--name", "t", "--version", "", "--out",
                      str(tmp_path / "libs")], "--version '': expected a semantic version")


@pytest.mark.parametrize("argv, words", [
    (["run", "--speed", "0.1", "--blend", "-1", "--quiet"], "--blend: expected a finite number"),  # was --.blend_s
    (["run", "--speed", "0.1", "--rate", "1e9", "--quiet"], "--rate: expected a finite number in (0, 10000]"),
    (["run", "--speed", "0.1", "--rate", "0.001", "--quiet"], "a control tick of 1000 s is too slow for any gait"),
])
def test_a_refused_option_is_named_as_typed(capsys, argv, words):
    """Messages named the setting behind a flag (`--.rate_hz`), and a rate too slow for any gait gave
    the period's range backwards ("[2000, 60] s")."""
    _refused(capsys, argv, words)


def test_an_rrd_named_as_the_log_the_command_is_about_to_write_is_refused(tmp_path, capsys):
    """The log did not exist yet, so a check of existing files passed, and the recording was renamed over
    the log at the end: the run's only log became a Rerun file."""
    log = tmp_path / "lg"
    _refused(capsys, ["run", "--quiet", "--speed", "0.1", "--duration", "1", "--log-dir", str(log),
                      "--rrd", str(log / "run.mcap")], "is the log this command reads or writes")
    assert not log.exists()
    out = tmp_path / "ev"
    _refused(capsys, ["evolve", "--evals", "0", "--init", "1", "--workers", "1", "--out", str(out),
                      "--rrd", str(out / "evolve.mcap"), "--no-progress"], "is the log this command reads or writes")


def test_two_outputs_of_one_name_are_refused(tmp_path, capsys):
    """Decision 0032: both were renamed over the one name at the run's end, exit 0: the CAN log was lost, or
    the run's own log replaced by the adaptation file."""
    _refused(capsys, ["run", "--quiet", "--speed", "0.1", "--duration", "1", "--bus", "can", "--interface",
                      "virtual", "--emulate", "--log", str(tmp_path / "L"), "--rrd", str(tmp_path / "out.log"),
                      "--can-log", str(tmp_path / "out.log")], "--can-log and --rrd name the same file")
    (tmp_path / "D").mkdir()
    _refused(capsys, ["run", "--quiet", "--speed", "0.1", "--duration", "1", "--adapt", "--adaptation",
                      str(tmp_path / "D" / "run.mcap"), "--log-dir", str(tmp_path / "D")],
             "the run log and --adaptation name the same file")
    assert sorted(os.listdir(tmp_path)) == ["D"] and os.listdir(tmp_path / "D") == []


def test_a_can_log_that_cannot_be_written_is_refused_before_the_bus_opens(capsys):
    _refused(capsys, ["run", "--bus", "can", "--emulate", "--speed", "0.1", "--duration", "1", "--quiet",
                      "--can-log", "/proc/x.asc"], "/proc/x.asc: cannot write the CAN log there")


def test_adapt_and_closed_loop_together_are_named_as_flags(capsys):
    _refused(capsys, ["run", "--adapt", "--closed-loop", "--speed", "0.1", "--duration", "1", "--quiet"],
             "--adapt and --closed-loop exclude each other")


def test_an_adaptation_file_in_a_directory_still_to_be_made_is_saved_there(tmp_path, capsys):
    """It was accepted by the writability check and then refused as "cannot lock the adaptation file (No such
    file or directory)"; the save would have made the directory."""
    path = tmp_path / "learned" / "robot.json"
    assert main(["run", "--quiet", "--speed", "0.0", "--duration", "0.1", "--adapt", "--adaptation", str(path)]) == 0
    assert path.is_file() and sorted(os.listdir(path.parent)) == ["robot.json"]

