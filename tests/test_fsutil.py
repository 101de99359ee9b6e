"""Atomic writes: the result is whole, and readable as a plain write would make it (run directories and
libraries are shared: a colleague on the workstation, the robot's own account)."""

import os
import stat

import pytest

from dyretkit.fsutil import atomic_path, atomic_write_text


def _mode(p) -> int:
    return stat.S_IMODE(os.stat(p).st_mode)


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_atomic_writes_get_the_mode_of_a_plain_write(tmp_path):
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_text(tmp_path / "a.txt", "x")
    with atomic_path(tmp_path / "b.png") as tmp:
        tmp.write_bytes(b"png")
    assert _mode(tmp_path / "a.txt") == _mode(plain) == 0o666 & ~_umask()
    assert _mode(tmp_path / "b.png") == _mode(plain)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.png", "plain.txt"]  # no temp left


def test_a_failed_write_leaves_the_old_file(tmp_path):
    target = tmp_path / "keep.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_exclusive_lock_refuses_a_second_holder_and_frees_on_exit(tmp_path):
    from dyretkit.errors import UserError
    from dyretkit.fsutil import exclusive_lock

    d = tmp_path / "run"
    with exclusive_lock(d, "run directory") as lock:
        assert lock == d / ".lock" and d.is_dir()
        with pytest.raises(UserError) as err, exclusive_lock(d, "run directory"):
            pass
        assert str(err.value) == f"{d}: run directory is in use by another process (lock {d / '.lock'})"
    with exclusive_lock(d, "run directory"):  # released: a later holder gets it
        pass


def test_exclusive_lock_is_released_when_the_holder_dies(tmp_path):
    import subprocess
    import sys

    from dyretkit.fsutil import exclusive_lock

    code = ("import sys,os;from pathlib import Path;from dyretkit.fsutil import exclusive_lock;"
            "cm=exclusive_lock(Path(sys.argv[1]),'x');cm.__enter__();print('held',flush=True);os._exit(9)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True)
    assert out.stdout.strip() == "held" and out.returncode == 9
    with exclusive_lock(tmp_path, "x"):
        pass


def test_a_write_to_a_file_the_user_named_goes_through_its_symlink(tmp_path):
    """Renaming over the link replaced it with a file and left its target stale."""
    target = tmp_path / "robot-a.json"
    link = tmp_path / "robot.json"
    link.symlink_to(target.name)  # dangling: the write creates the target
    atomic_write_text(link, "one", follow_links=True)
    assert link.is_symlink() and target.read_text() == "one"
    atomic_write_text(link, "two", follow_links=True)
    assert link.is_symlink() and target.read_text() == "two"
    with atomic_path(link, follow_links=True) as tmp:
        tmp.write_text("three")
    assert link.is_symlink() and target.read_text() == "three"


def test_a_link_planted_among_a_commands_own_files_is_replaced_not_written_through(tmp_path):
    """run.json in a run directory on a shared disk: a link someone put there must not send the write to
    the file it names."""
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    planted = tmp_path / "run.json"
    planted.symlink_to(victim)
    atomic_write_text(planted, "{}")
    assert not planted.is_symlink() and planted.read_text() == "{}" and victim.read_text() == "keep"
    (tmp_path / "a.png").symlink_to(victim)
    with atomic_path(tmp_path / "a.png") as tmp:
        tmp.write_bytes(b"png")
    assert victim.read_text() == "keep"


def test_a_symlink_loop_and_an_unwritable_place_are_refused_in_one_line(tmp_path):
    from dyretkit.errors import UserError
    from dyretkit.fsutil import check_writable

    loop = tmp_path / "a"
    loop.symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(loop)
    with pytest.raises(UserError, match="a symlink loop"):
        atomic_write_text(loop, "x", follow_links=True)
    with pytest.raises(UserError, match="a symlink loop"):
        check_writable(loop, "adaptation file")
    assert loop.is_symlink()
    with pytest.raises(UserError, match="cannot write the adaptation file there"):
        check_writable("/proc/robot.json", "adaptation file")
    with pytest.raises(UserError, match="is a directory"):
        check_writable(tmp_path, "adaptation file")
    check_writable(tmp_path / "new" / "deeper" / "robot.json", "adaptation file")  # made at the write
    assert not (tmp_path / "new").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_a_write_that_cannot_start_names_the_file_asked_for_not_its_temp():
    with pytest.raises(OSError) as exc:
        atomic_write_text("/proc/robot.json", "x")
    assert exc.value.filename == "/proc/robot.json"
