"""`dyret ... | head -1`: a reader that goes away ends the printing, not the command (decision 0035). Real
subprocesses whose stdout (and stderr) is a pipe whose read end was closed before they started, so their
first write meets EPIPE, as it does once `head` has its line and exits. The old code printed
"dyret: error: Broken pipe", exit 2, and for `dyret run` skipped the exit status a fault gives (exit 1 and
its reason)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]


def _dyret(*argv: str, stderr_too: bool = False, tmp: Path) -> tuple[int, str]:
    """Run `dyret argv` with its stdout (and with `stderr_too` its stderr: `2>&1 | head -1`) on a pipe nobody
    reads any more; the exit status and what it wrote on stderr (when stderr is a file)."""
    read, write = os.pipe()
    os.close(read)  # the reader has gone before the first write
    err_file = tmp / "stderr.txt"
    with open(err_file, "w") as err:
        try:
            rc = subprocess.run([sys.executable, "-m", "dyretkit.cli", *argv], cwd=tmp, stdout=write,
                                stderr=write if stderr_too else err, timeout=300, check=False).returncode
        finally:
            os.close(write)
    return rc, err_file.read_text()


def _events(log: Path) -> list[dict]:
    with open(log / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None, "the log has no summary: it was not closed"
        # std_msgs/String in CDR: a 4-byte encapsulation header, the length (with its NUL), the text
        return [json.loads(m.data[8:8 + int.from_bytes(m.data[4:8], "little") - 1])
                for _, _, m in reader.iter_messages(topics=["/events"])]


def test_a_run_whose_reader_left_ramps_to_rest_closes_its_log_and_exits_141_quietly(tmp_path):
    log = tmp_path / "log"
    rc, err = _dyret("run", "--speed", "0.05", "--duration", "1.5", "--quiet", "--log-dir", str(log), tmp=tmp_path)
    assert rc == 141, err  # the shell's status for SIGPIPE (dyretkit.cli.READER_GONE_STATUS)
    assert err == f"dyret: logging to {log}\n", err  # no traceback, no "Broken pipe", no "Exception ignored"
    states = [e for e in _events(log) if e.get("kind") == "state"]
    assert [s["to"] for s in states][-3:] == ["stopping", "standing", "disarmed"], states


def test_a_faulted_run_whose_reader_left_still_exits_1_with_its_reason(tmp_path):
    """A CAN run with no firmware faults: the report nobody reads is dropped, the fault is still said."""
    rc, err = _dyret("run", "--bus", "can", "--speed", "0.05", "--duration", "0.5", "--quiet", tmp=tmp_path)
    assert rc == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("dyret: run ended in fault: ") and "no telemetry from the firmware" in last, err
    assert "Broken pipe" not in err and "Traceback" not in err


def test_a_run_whose_stdout_and_stderr_both_went_finishes_its_log(tmp_path):
    """`dyret run ... 2>&1 | head -1`: even the error line about the pipe could not be written (the old code
    then died with a traceback nobody saw, exit 1)."""
    log = tmp_path / "log"
    rc, _ = _dyret("run", "--speed", "0.05", "--duration", "1.5", "--log-dir", str(log), stderr_too=True,
                   tmp=tmp_path)
    assert rc == 141
    assert [e for e in _events(log) if e.get("kind") == "state"][-1]["to"] == "disarmed"


def test_library_inspect_and_help_into_a_closed_pipe_exit_141_saying_nothing(tmp_path):
    for argv in (["library", "inspect", str(ROOT / "primitives/dyret-default/3.0.0"), "--no-png"], ["--help"]):
        rc, err = _dyret(*argv, tmp=tmp_path)
        assert (rc, err) == (141, ""), (argv, rc, err)


def _dyret_to_full_disk(*argv: str, tmp: Path) -> tuple[int, str]:
    """`dyret argv > /dev/full`: every write to stdout fails with ENOSPC (a full disk)."""
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "dyretkit.cli", *argv], cwd=tmp, stdout=full, stderr=subprocess.PIPE,
                           text=True, timeout=300, check=False)
    return p.returncode, p.stderr


def test_an_output_on_a_full_disk_is_one_line_at_the_end_and_a_fault_keeps_its_status(tmp_path):
    """A report that cannot be written is said once, last; the command's work and its own status stand: a
    faulted run still exits 1 with its reason (the old code ended "dyret: error: No space left on device",
    exit 2, the fault unsaid), a command that only prints exits 2."""
    rc, err = _dyret_to_full_disk("run", "--bus", "can", "--speed", "0.05", "--duration", "0.5", "--quiet",
                                  tmp=tmp_path)
    lines = err.strip().splitlines()
    assert rc == 1 and lines[-1] == ("dyret: error: the output could not be written (No space left on device): "
                                     "it is incomplete"), err
    assert lines[-2].startswith("dyret: run ended in fault: ") and "Traceback" not in err, err
    rc, err = _dyret_to_full_disk("library", "inspect", str(ROOT / "primitives/dyret-default/3.0.0"), "--no-png",
                                  tmp=tmp_path)
    assert (rc, err) == (2, "dyret: error: the output could not be written (No space left on device): it is "
                            "incomplete\n")


def test_a_descriptor_closed_before_the_start_takes_the_output_without_a_word(tmp_path):
    """`dyret ... >&-` and `2>&-` (Python's stream is None): the report goes nowhere, as print() on None
    does, exit 0; a bad input still exits 2 (the old code died writing its error to None: a traceback, exit
    1), and a run still closes its log."""
    lib = str(ROOT / "primitives/dyret-default/3.0.0")

    def sh(line: str) -> subprocess.CompletedProcess:
        return subprocess.run(["sh", "-c", f"exec {sys.executable} -m dyretkit.cli {line}"], cwd=tmp_path,
                              capture_output=True, text=True, timeout=300, check=False)

    p = sh(f"library inspect {lib} --no-png >&-")
    assert (p.returncode, p.stderr) == (0, ""), p.stderr
    assert sh("library inspect /no/such/library 2>&-").returncode == 2
    log = tmp_path / "log"
    assert sh(f"run --speed 0.05 --duration 1.5 --log-dir {log} >&- 2>&-").returncode == 0
    assert [e for e in _events(log) if e.get("kind") == "state"][-1]["to"] == "disarmed"
