"""--rerun-connect: a run streams to a live Rerun viewer (here the headless `rerun --save`, which listens like
a viewer and writes what it receives); a missing viewer is a one-line error before any file is written."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rrd_support import rrd_rows

from dyretkit.errors import UserError
from dyretkit.record import Recorder, simrun


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, proc: subprocess.Popen, seconds: float = 30.0) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"rerun exited with {proc.returncode}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.1)
    pytest.fail("rerun --save did not start listening")


def _stop(proc: subprocess.Popen) -> None:
    """Ctrl-C, as a user stops the viewer ("Abort with Ctrl-C": it closes the file). Once in a CI run on the
    loaded 2 cores its shutdown outlasted 30 s; then it is terminated, and the test still judges the run by
    what the file holds (a viewer that had not written the stream fails the row counts below)."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.realtime
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # rerun --save writes the legacy, footer-less form
def test_run_streams_to_a_live_viewer(tmp_path):
    rerun_bin = str(Path(sys.executable).with_name("rerun"))  # the viewer binary rerun-sdk installs
    port = _free_port()
    received = tmp_path / "received.rrd"
    proc = subprocess.Popen([rerun_bin, "--port", str(port), "--save", str(received)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_listening(port, proc)
        with Recorder(tmp_path / "run", metadata={"live": "yes"}, rerun_connect=f"127.0.0.1:{port}") as rec:
            simrun.run(rec, 0.5)
        time.sleep(0.5)
    finally:
        _stop(proc)
    rows = rrd_rows(received)[0]
    assert rows["/world/robot/base"] == 50 and rows["/joints/fl_j0/measured"] == 51
    assert (tmp_path / "run" / "run.mcap").is_file()


def test_missing_viewer_is_a_user_error_before_any_file(tmp_path):
    with pytest.raises(UserError, match="no Rerun viewer listening"):
        Recorder(tmp_path / "run", metadata={}, rerun_connect=f"127.0.0.1:{_free_port()}")
    assert not (tmp_path / "run").exists()
    with pytest.raises(UserError, match="expected HOST:PORT"):
        Recorder(tmp_path / "run", metadata={}, rerun_connect="host:port:x")
