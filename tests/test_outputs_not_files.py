"""Outputs that are not files (decision 0032): `-`, a FIFO, a socket or a device (`/dev/stdout`, `/dev/null`)
are refused in one line, exit 2, before any work. Every output is written to a temp file and renamed over
its name, so the rename replaced the FIFO (its reader got nothing) or the device node (root's
`dyret library inspect --png /dev/null` replaced /dev/null with a PNG); `/dev/stdout` failed only as
"No such file or directory", `--log /dev/stdout` as "File exists"."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest

from dyretkit.cli import main

RUN = ["run", "--speed", "0.1", "--duration", "1", "--quiet"]


@pytest.fixture
def fifo(tmp_path) -> Path:
    p = tmp_path / "pipe"
    os.mkfifo(p)
    return p


def _still_a_fifo(p: Path) -> bool:
    return stat.S_ISFIFO(os.stat(p).st_mode)


@pytest.mark.parametrize("argv, what", [
    (["library", "inspect", "dyret-default", "--png", "{out}"], "the PNG figure"),
    (RUN + ["--log", "{tmp}/logs", "--rrd", "{out}"], "the Rerun recording"),
    (RUN + ["--bus", "can", "--interface", "virtual", "--emulate", "--can-log", "{out}"], "the CAN log"),
    (RUN + ["--adapt", "--adaptation", "{out}"], "the adaptation file"),
])
def test_an_output_that_is_a_fifo_is_refused_before_the_work_and_stays_a_fifo(argv, what, fifo, tmp_path, capsys):
    args = [a.format(out=fifo, tmp=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"dyret: error: {fifo}: is a pipe (FIFO), not a file: {what} is written to a file and renamed "
                   "into place, which a pipe, terminal or device cannot take; give a file name"]
    assert _still_a_fifo(fifo) and not (tmp_path / "logs").exists()


def test_a_symlink_to_a_socket_is_followed_and_refused(tmp_path, capsys):
    """What `/dev/stdout` is: a link to the pipe or terminal the shell gave (here a socket, which any user
    may make)."""
    sock = socket.socket(socket.AF_UNIX)
    try:
        sock.bind(str(tmp_path / "s"))
        (tmp_path / "stdout").symlink_to(tmp_path / "s")
        assert main(["library", "inspect", "dyret-default", "--png", str(tmp_path / "stdout")]) == 2
        assert "stdout: is a socket, not a file" in capsys.readouterr().err
        assert stat.S_ISSOCK(os.lstat(tmp_path / "s").st_mode)
    finally:
        sock.close()


def test_a_dash_is_not_stdout_and_not_a_file_named_dash(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(RUN + ["--log", "logs", "--rrd", "-"]) == 2
    assert "-: the Rerun recording is written to a file, not to stdout" in capsys.readouterr().err
    assert main(RUN + ["--log", "-"]) == 2
    assert "-: a directory is needed here, not stdout" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == []


@pytest.mark.parametrize("argv, words", [
    (RUN + ["--log", "{out}"], "not a directory (--log takes a directory)"),
    (RUN + ["--log-dir", "{out}"], "not a directory (--log-dir takes a directory)"),
    (["export", "{tmp}/no-run", "--name", "lab", "--version", "1.0.0", "--out", "{out}"],
     "not a directory (--out takes the libraries root, a directory)"),
])
def test_a_directory_option_given_a_fifo_says_it_is_not_a_directory(argv, words, fifo, tmp_path, capsys):
    assert main([a.format(out=fifo, tmp=tmp_path) for a in argv]) == 2
    assert capsys.readouterr().err.strip() == f"dyret: error: {fifo}: {words}"
    assert _still_a_fifo(fifo)
