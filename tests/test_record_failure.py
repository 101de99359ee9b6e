"""The Recorder under a full disk and under a second writer: it fails once, loudly, and never again."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

from dyretkit.errors import UserError
from dyretkit.record import Recorder
from dyretkit.record import mcap_log as mcap_log_module
from dyretkit.record.reader import LogReader


def _count(path, topic: str) -> int:
    return sum(1 for e in LogReader(path).entries() if e.topic == topic)


def test_a_write_failure_latches_and_close_does_not_touch_the_file_again(tmp_path):
    rec = Recorder(tmp_path, metadata={}, flush_period_s=1e6)
    for k in range(50):
        rec.setpoints(k, np.zeros(12))
    rec.flush()  # one whole chunk on disk
    tries = []

    def disk_full(*args, **kwargs):
        tries.append(args)
        raise OSError(28, "No space left on device")

    rec.mcap.write_cdr = disk_full
    with pytest.raises(OSError, match="No space"):
        rec.setpoints(50, np.zeros(12))
    assert rec.failed is not None and "No space left" in rec.failed
    rec.setpoints(51, np.zeros(12))  # ignored: no exception, no write
    rec.event(52, "x", {})
    rec.flush()
    rec.close()
    rec.close()
    assert len(tries) == 1
    # the log holds what reached the disk, readable as after a kill; and the directory is free again
    assert _count(tmp_path / "run.mcap", "/joint_setpoints") == 50
    with pytest.raises(UserError, match="already holds a run log"):
        Recorder(tmp_path, metadata={})


def test_two_recorders_on_one_directory_at_once_the_second_fails_and_nothing_is_lost(tmp_path, monkeypatch):
    """The race the existence check alone loses: both recorders check before either has created run.mcap."""
    first_checked = threading.Event()
    second_done = threading.Event()
    real_init = mcap_log_module.McapLog.__init__

    def slow_init(self, *a, **kw):
        if threading.current_thread().name == "first":
            first_checked.set()
            second_done.wait(5)
        real_init(self, *a, **kw)

    monkeypatch.setattr(mcap_log_module.McapLog, "__init__", slow_init)
    out: dict = {}

    def first():
        out["first"] = Recorder(tmp_path, metadata={"who": "first"})

    t = threading.Thread(target=first, name="first")
    t.start()
    assert first_checked.wait(5)
    try:
        with pytest.raises(UserError) as err:
            Recorder(tmp_path, metadata={"who": "second"})
    finally:
        second_done.set()
        t.join()
    assert str(err.value) == (f"{tmp_path}: run log directory is in use by another process "
                              f"(lock {tmp_path / '.lock'})")
    rec = out["first"]
    rec.setpoints(1, np.zeros(12))
    rec.close()
    assert _count(tmp_path / "run.mcap", "/joint_setpoints") == 1


def _zero_link_count(monkeypatch) -> None:
    """fstat as a FUSE filesystem that leaves st_nlink unset answers it (android-file-transfer-linux
    PR 283, keywhiz-fs PR 76): 0 for every open file. No such filesystem mounts here."""
    real = os.fstat

    def fstat(fd):
        st = real(fd)
        return os.stat_result((st.st_mode, st.st_ino, st.st_dev, 0, *tuple(st)[4:]))

    monkeypatch.setattr(os, "fstat", fstat)


def test_a_log_on_a_filesystem_reporting_no_links_closes_as_kept(tmp_path, monkeypatch):
    """The close's check for a log removed under the run read a link count of 0 as removed: on such a
    filesystem every complete run ended "log gone", exit 1. The path still naming the file is what says so."""
    _zero_link_count(monkeypatch)
    rec = Recorder(tmp_path, metadata={}, flush_period_s=1e6)
    for k in range(5):
        rec.setpoints(k, np.zeros(12))
    rec.close()
    assert rec.failed is None
    assert _count(tmp_path / "run.mcap", "/joint_setpoints") == 5


@pytest.mark.parametrize("how", ["removed", "replaced"])
def test_a_log_removed_or_replaced_under_the_run_still_fails_its_close(tmp_path, monkeypatch, how):
    _zero_link_count(monkeypatch)
    log = mcap_log_module.McapLog(tmp_path / "run.mcap", {}, metadata={}, metadata_name="m")
    (tmp_path / "run.mcap").unlink()
    if how == "replaced":
        (tmp_path / "run.mcap").write_bytes(b"another file")
    with pytest.raises(FileNotFoundError, match="removed while it was written"):
        log.close()
