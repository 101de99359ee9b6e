"""A symlink another user planted in a shared directory (sticky and world-writable, as /tmp) is never
followed by a write (decision 0035): the attack Linux's fs.protected_symlinks blocks, off on this host.
The tests run as root, make the shared directory and plant the links as uid 65534 (`os.lchown`); each write
went through the link on the old code (replacing or creating the file it names)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dyretkit.cli import main
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_write_text, check_writable, exclusive_file_lock, exclusive_lock
from dyretkit.record.mcap_log import McapLog

NOBODY = 65534
ROOT = Path(__file__).resolve().parents[1]

# planting another user's link (lchown) needs root, as these tests run here and in CI
as_root = pytest.mark.skipif(os.geteuid() != 0, reason="planting another user's link needs root (lchown)")


@pytest.fixture
def shared(tmp_path: Path) -> Path:
    d = tmp_path / "shared"
    d.mkdir()
    d.chmod(0o1777)  # /tmp's mode
    return d


def plant(link: Path, target: Path, uid: int = NOBODY) -> Path:
    link.symlink_to(target)
    os.lchown(link, uid, uid)
    return link


@as_root
def test_a_planted_link_to_a_file_is_not_written_through(shared, tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text("precious")
    link = plant(shared / "robot.json", victim)
    with pytest.raises(UserError, match=r"refusing to write through .*robot\.json, a symlink owned by uid 65534"):
        atomic_write_text(link, "{}", follow_links=True)
    with pytest.raises(UserError, match="uid 65534"):
        check_writable(link, "adaptation file")
    assert victim.read_text() == "precious" and link.is_symlink()


@as_root
def test_a_planted_dangling_link_creates_nothing_through_the_cli(shared, tmp_path, capsys):
    """`dyret library inspect --png /tmp/x.png`: the old code drew the figure into the file the link named."""
    made = tmp_path / "elsewhere.png"
    link = plant(shared / "x.png", made)
    assert main(["library", "inspect", str(ROOT / "primitives/dyret-default/3.0.0"), "--png", str(link)]) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"dyret: error: {link}: refusing to write through") and err.count("\n") == 1, err
    assert out == "" and not made.exists()


@as_root
def test_a_planted_link_on_the_way_to_a_directory_is_not_followed(shared, tmp_path):
    """A link as a directory of the path (`/tmp/d/out.txt`, `--out /tmp/evo`), not only as its file."""
    victim_dir = tmp_path / "victim"
    victim_dir.mkdir()
    d = plant(shared / "d", victim_dir)
    with pytest.raises(UserError, match=r"through .*shared/d, a symlink owned by uid 65534"):
        atomic_write_text(d / "out.txt", "x")
    with pytest.raises(UserError, match="uid 65534"), exclusive_lock(d, "run directory"):
        pass
    with pytest.raises(UserError, match="uid 65534"):
        McapLog(d / "run.mcap", {}, metadata={}, metadata_name="run")
    assert list(victim_dir.iterdir()) == []


@as_root
def test_a_run_log_is_not_created_through_a_planted_link(shared, tmp_path):
    """`--log-dir /tmp`: the log's own file, opened for writing where it stands."""
    made = tmp_path / "made.mcap"
    plant(shared / "run.mcap", made)
    with pytest.raises(UserError, match="uid 65534"):
        McapLog(shared / "run.mcap", {}, metadata={}, metadata_name="run")
    assert not made.exists()


@as_root
@pytest.mark.parametrize("uid", [NOBODY, 0])
def test_a_lock_file_is_never_a_link(shared, tmp_path, uid):
    """The adaptation file's lock beside it (`/tmp/.robot.json.lock`): O_CREAT made the file a planted link
    named, even the writer's own; a lock file is ours and plain."""
    made = tmp_path / "made"
    lock = plant(shared / ".robot.json.lock", made, uid)
    with pytest.raises(UserError, match=r"its lock file .* is a symlink"), \
            exclusive_file_lock(shared / "robot.json", "adaptation file"):
        pass
    assert not made.exists() and lock.is_symlink()


@as_root
def test_the_writers_own_link_and_a_link_outside_a_shared_directory_are_followed(shared, tmp_path):
    """The rule is the kernel's, not "no links": your own link in /tmp, a link the directory's owner made,
    and anyone's link in a directory that is not shared are written through as before."""
    own, by_owner = tmp_path / "own.txt", tmp_path / "owner.txt"
    atomic_write_text(plant(shared / "mine.txt", own, os.geteuid()), "a", follow_links=True)
    shared_by_nobody = tmp_path / "nobody-tmp"
    shared_by_nobody.mkdir()
    shared_by_nobody.chmod(0o1777)
    os.chown(shared_by_nobody, NOBODY, NOBODY)
    atomic_write_text(plant(shared_by_nobody / "theirs.txt", by_owner), "b", follow_links=True)
    private = tmp_path / "private"
    private.mkdir()
    elsewhere = tmp_path / "elsewhere.txt"
    atomic_write_text(plant(private / "link.txt", elsewhere), "c", follow_links=True)
    assert (own.read_text(), by_owner.read_text(), elsewhere.read_text()) == ("a", "b", "c")


def test_a_png_the_user_named_through_their_own_link_is_written_where_the_link_points(tmp_path, capsys):
    """`dyret library inspect --png latest.png` with latest.png the user's link to figures/lib.png: the figure
    lands in figures/lib.png, the link stays (the heatmap's writer replaced the link with a file while
    `bench reach` and `replay` wrote through theirs: decision 0032's "found and left")."""
    figures = tmp_path / "figures"
    figures.mkdir()
    link = tmp_path / "latest.png"
    link.symlink_to(figures / "lib.png")
    assert main(["library", "inspect", str(ROOT / "primitives/dyret-default/3.0.0"), "--png", str(link)]) == 0
    capsys.readouterr()
    assert link.is_symlink() and (figures / "lib.png").read_bytes().startswith(b"\x89PNG")


@as_root
@pytest.mark.parametrize("flag", ["log_dir", "log"])
def test_a_run_log_through_a_planted_link_is_refused_with_the_other_outputs(shared, tmp_path, flag):
    """`dyret run --log-dir /tmp/logs/run1` (or `--log /tmp/logs`) with /tmp/logs another user's link: refused
    by `check_outputs`, before any bus opens, as 0032 refuses a log directory that is not one (it was refused
    only when the recorder took the directory's lock, after the bus)."""
    import argparse

    from dyretkit.runtime.cli import check_outputs

    victim = tmp_path / "victim"
    victim.mkdir()
    logs = plant(shared / "logs", victim)
    args = argparse.Namespace(**{"log": None, "log_dir": None, flag: str(logs / "run1" if flag == "log_dir" else logs)})
    with pytest.raises(UserError, match="a symlink owned by uid 65534"):
        check_outputs(args)
    assert list(victim.iterdir()) == []
