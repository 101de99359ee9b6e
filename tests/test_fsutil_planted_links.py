"""A symlink another user planted in a shared directory (sticky and world-writable, as /tmp) is never
followed by a write (decision 0035): the attack Linux's fs.protected_symlinks blocks, off on this host.
As root the tests plant the links as uid 65534 (`os.lchown`), as anyone else they make the writer another
user (`Planter`); each write went through the link on the old code (replacing or creating the file it names)."""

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


class Planter:
    """Another user who plants links. As root (here, and in CI) that user is uid 65534: the links are
    `os.lchown`ed to it in a shared directory of root's. As anyone else no link can be given away, so the
    roles turn round: the links are the test user's own, planted in /tmp (root's, sticky, world-writable),
    and the writer is made uid 65534 (what `fsutil` reads as the writer's uid). Either way the rule sees a
    link whose owner is neither the writer nor the directory's owner, and no test is skipped."""

    def __init__(self, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        self.root = os.geteuid() == 0
        self._monkeypatch, self._real_euid = monkeypatch, os.geteuid()
        self._planted: list[Path] = []
        if self.root:
            self.other = NOBODY
            self.shared = tmp_path / "shared"
            self.shared.mkdir()
            self.shared.chmod(0o1777)  # /tmp's mode
        else:
            self.other = os.geteuid()
            tmp = Path("/tmp")
            st = tmp.stat()
            assert st.st_mode & 0o1002 == 0o1002 and st.st_uid != self.other, "/tmp must be sticky and not ours"
            self.shared = tmp
            writer = NOBODY if self.other != NOBODY else NOBODY - 1
            monkeypatch.setattr(os, "geteuid", lambda: writer)  # the writer is someone else

    def __truediv__(self, name: str) -> Path:
        """A name in the shared directory: /tmp is everyone's, so there each test's names are its own."""
        if self.root:
            return self.shared / name
        lock = name.startswith(".") and name.endswith(".lock")
        base = name[1:-5] if lock else name
        unique = f"dyret-test-{os.getpid()}-{id(self)}-{base}"
        path = self.shared / (f".{unique}.lock" if lock else unique)
        self._planted.append(path)
        return path

    def plant(self, link: Path, target: Path, uid: int | None = None) -> Path:
        """`link` -> `target`, owned by the other user (or, as root, by `uid`)."""
        link.symlink_to(target)
        if self.root:
            os.lchown(link, self.other if uid is None else uid, self.other if uid is None else uid)
        return link

    def own_by_other(self, directory: Path) -> None:
        """Make `directory` the other user's (as anyone else, the test user made it: it already is)."""
        if self.root:
            os.chown(directory, NOBODY, NOBODY)

    def writer_owns_links(self) -> None:
        """From now on the writer is the links' owner (as root: they are lchowned to root's own uid)."""
        if not self.root:
            self._monkeypatch.setattr(os, "geteuid", lambda: self._real_euid)

    def writers_uid(self) -> int:
        return 0 if self.root else self._real_euid

    def close(self) -> None:
        for link in self._planted:
            link.unlink(missing_ok=True)


@pytest.fixture
def planter(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    p = Planter(tmp_path, monkeypatch)
    yield p
    p.close()


def test_a_planted_link_to_a_file_is_not_written_through(planter, tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text("precious")
    link = planter.plant(planter / "robot.json", victim)
    with pytest.raises(UserError, match=rf"refusing to write through .*robot\.json, a symlink owned by uid {planter.other}"):
        atomic_write_text(link, "{}", follow_links=True)
    with pytest.raises(UserError, match=f"uid {planter.other}"):
        check_writable(link, "adaptation file")
    assert victim.read_text() == "precious" and link.is_symlink()


def test_a_planted_dangling_link_creates_nothing_through_the_cli(planter, tmp_path, capsys):
    """`dyret library inspect --png /tmp/x.png`: the old code drew the figure into the file the link named."""
    made = tmp_path / "elsewhere.png"
    link = planter.plant(planter / "x.png", made)
    assert main(["library", "inspect", str(ROOT / "primitives/dyret-default/3.0.0"), "--png", str(link)]) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"dyret: error: {link}: refusing to write through") and err.count("\n") == 1, err
    assert out == "" and not made.exists()


def test_a_planted_link_on_the_way_to_a_directory_is_not_followed(planter, tmp_path):
    """A link as a directory of the path (`/tmp/d/out.txt`, `--out /tmp/evo`), not only as its file."""
    victim_dir = tmp_path / "victim"
    victim_dir.mkdir()
    d = planter.plant(planter / "d", victim_dir)
    with pytest.raises(UserError, match=rf"through .*d, a symlink owned by uid {planter.other}"):
        atomic_write_text(d / "out.txt", "x")
    with pytest.raises(UserError, match=f"uid {planter.other}"), exclusive_lock(d, "run directory"):
        pass
    with pytest.raises(UserError, match=f"uid {planter.other}"):
        McapLog(d / "run.mcap", {}, metadata={}, metadata_name="run")
    assert list(victim_dir.iterdir()) == []


def test_a_run_log_is_not_created_through_a_planted_link(planter, tmp_path):
    """`--log-dir /tmp`: the log's own file, opened for writing where it stands."""
    made = tmp_path / "made.mcap"
    planter.plant(planter / "run.mcap", made)
    with pytest.raises(UserError, match=f"uid {planter.other}"):
        McapLog(planter / "run.mcap", {}, metadata={}, metadata_name="run")
    assert not made.exists()


@pytest.mark.parametrize("uid", [NOBODY, 0])
def test_a_lock_file_is_never_a_link(planter, tmp_path, uid):
    """The adaptation file's lock beside it (`/tmp/.robot.json.lock`): O_CREAT made the file a planted link
    named, even the writer's own; a lock file is ours and plain."""
    made = tmp_path / "made"
    lock = planter.plant(planter / ".robot.json.lock", made, uid)
    with pytest.raises(UserError, match=r"its lock file .* is a symlink"), \
            exclusive_file_lock(planter / "robot.json", "adaptation file"):
        pass
    assert not made.exists() and lock.is_symlink()


def test_the_writers_own_link_and_a_link_outside_a_shared_directory_are_followed(planter, tmp_path):
    """The rule is the kernel's, not "no links": your own link in /tmp, a link the directory's owner made,
    and anyone's link in a directory that is not shared are written through as before."""
    own, by_owner = tmp_path / "own.txt", tmp_path / "owner.txt"
    shared_by_other = tmp_path / "other-tmp"
    shared_by_other.mkdir()
    shared_by_other.chmod(0o1777)
    planter.own_by_other(shared_by_other)
    atomic_write_text(planter.plant(shared_by_other / "theirs.txt", by_owner), "b", follow_links=True)
    private = tmp_path / "private"
    private.mkdir()
    elsewhere = tmp_path / "elsewhere.txt"
    atomic_write_text(planter.plant(private / "link.txt", elsewhere), "c", follow_links=True)
    planter.writer_owns_links()
    atomic_write_text(planter.plant(planter / "mine.txt", own, planter.writers_uid()), "a", follow_links=True)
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


@pytest.mark.parametrize("flag", ["log_dir", "log"])
def test_a_run_log_through_a_planted_link_is_refused_with_the_other_outputs(planter, tmp_path, flag):
    """`dyret run --log-dir /tmp/logs/run1` (or `--log /tmp/logs`) with /tmp/logs another user's link: refused
    by `check_outputs`, before any bus opens, as 0032 refuses a log directory that is not one (it was refused
    only when the recorder took the directory's lock, after the bus)."""
    import argparse

    from dyretkit.runtime.cli import check_outputs

    victim = tmp_path / "victim"
    victim.mkdir()
    logs = planter.plant(planter / "logs", victim)
    args = argparse.Namespace(**{"log": None, "log_dir": None, flag: str(logs / "run1" if flag == "log_dir" else logs)})
    with pytest.raises(UserError, match=f"a symlink owned by uid {planter.other}"):
        check_outputs(args)
    assert list(victim.iterdir()) == []


def test_a_link_planted_after_the_check_is_not_written_through_by_the_log(planter, tmp_path, monkeypatch):
    """The race the check alone loses: another user plants `/tmp/run.mcap` between `refuse_planted_links`
    (which found nothing there) and the log's open, which followed the link and truncated its target. The
    planter's move is made in that window; the log is opened exclusively (O_EXCL follows no link)."""
    import dyretkit.record.mcap_log as mcap_log

    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    real = mcap_log.refuse_planted_links

    def checked_then_planted(path):
        real(path)
        planter.plant(planter / "run.mcap", victim)

    monkeypatch.setattr(mcap_log, "refuse_planted_links", checked_then_planted)
    with pytest.raises(UserError, match="cannot write the log: the name is taken"):
        McapLog(planter / "run.mcap", {}, metadata={}, metadata_name="run")
    assert victim.read_text() == "keep"
