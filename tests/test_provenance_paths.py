"""Provenance without machine paths (issue 26): no file the repository ships names a folder of the machine it
was made on, and records written from now on (run logs, evolve runs, exported manifests) store paths
relative to the repository or the run, or the run's id."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from dyretkit.resources import OUTSIDE, REPO, portable_command, portable_path

SHIPPED = ("models", "primitives", "sim", "firmware_iface", "docs")
BINARY = {".png", ".npz", ".mjb", ".rrd", ".mcap", ".jpg", ".pdf", ".blf", ".gz", ".stl", ".obj"}
# the roots under which a machine keeps its users' and jobs' files; ROS topics (/cmd_vel) and the kernel's
# pseudo-files the docs name as refused inputs (/dev/zero, /proc/x) start elsewhere
MACHINE_PATH = re.compile(r"(?<![\w.~-])/(?:home|root|work|Users|mnt|opt|srv|tmp|var|media|Volumes|private|"
                          r"builds|scratch|data|runner|github)/[\w.-]")
WINDOWS_PATH = re.compile(r"(?<![\w])[A-Za-z]:\\\\?[\w]")


def _shipped_text_files() -> list[Path]:
    files = [REPO / "README.md"]
    for folder in SHIPPED:
        files += [p for p in (REPO / folder).rglob("*") if p.is_file() and p.suffix.lower() not in BINARY]
    return sorted(files)


def test_no_shipped_file_holds_an_absolute_path():
    here = str(REPO)
    found = []
    for p in _shipped_text_files():
        try:
            text = p.read_text()
        except UnicodeDecodeError:
            continue  # a binary file with an unusual name
        for n, line in enumerate(text.splitlines(), 1):
            if here in line or MACHINE_PATH.search(line) or WINDOWS_PATH.search(line):
                found.append(f"{p.relative_to(REPO)}:{n}: {line.strip()[:120]}")
    assert not found, "\n".join(found)


def test_the_scan_would_see_the_paths_it_looks_for():
    for line in ('"run_dir": "/work/runs/robust3"', "--out /home/me/x", f"{REPO}/sim", "C:\\Users\\me"):
        assert str(REPO) in line or MACHINE_PATH.search(line) or WINDOWS_PATH.search(line), line
    for line in ("/cmd_vel", "/dyret/estop", "m/s and rad/s", "/dev/zero is refused", "…/robust3", "runs/x"):
        assert not (MACHINE_PATH.search(line) or WINDOWS_PATH.search(line)), line


def test_a_path_is_recorded_relative_to_the_repository_the_run_or_as_its_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert portable_path(REPO / "sim" / "suites" / "default.yaml") == "sim/suites/default.yaml"
    assert portable_path(tmp_path / "runs" / "a") == "runs/a"  # below the working directory
    assert portable_path("/elsewhere/runs/robust3") == f"{OUTSIDE}/robust3"  # the run's id
    assert portable_path(tmp_path / "r" / "x.yaml", base=tmp_path / "r") == "x.yaml"
    assert portable_path("relative/stays") == "relative/stays"
    assert portable_command(["/venv/bin/dyret", "export", "/elsewhere/robust3", "--out=/elsewhere/libs",
                             "--name", "a b"]) == f"dyret export {OUTSIDE}/robust3 --out={OUTSIDE}/libs --name 'a b'"


def test_an_export_records_no_absolute_path(tmp_path, monkeypatch):
    """`dyret export` of a run outside the working directory writes a manifest that names the run by its
    id, and its command lines with no machine path."""
    from library_support import make_run_dir  # a real run directory, as `dyret evolve` makes it

    from dyretkit.cli import main

    run = tmp_path / "elsewhere" / "myrun"
    make_run_dir(run)
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["export", str(run), "--name", "t", "--version", "1.0.0", "--out", str(tmp_path / "libs")]) == 0
    manifest = (tmp_path / "libs" / "t" / "1.0.0" / "manifest.json").read_text()
    assert str(tmp_path) not in manifest
    export = json.loads(manifest)["provenance"]["export"]
    assert export["run_id"] == "myrun" and export["run_dir"] == f"{OUTSIDE}/myrun"
    assert export["command_line"].startswith(f"dyret export {OUTSIDE}/myrun ")


@pytest.mark.parametrize("argv0", ["/abs/venv/bin/dyret", "dyret"])
def test_a_run_log_records_the_command_by_name(argv0):
    from dyretkit.record.recorder import base_metadata

    meta = base_metadata([argv0, "run", "--log", "/abs/where/logs"])
    assert meta["command_line"] == f"dyret run --log {OUTSIDE}/logs"
