"""Atomic file writes: a crash or kill leaves either the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from dyretkit.errors import UserError
from dyretkit.userdata import a_or_an


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp/mkdtemp make private entries (0600/0700); what we write is for sharing (run directories on a
# lab workstation, libraries copied to the robot), so a finished file gets the mode a plain open() gives.
# The umask is read once, at import, before any thread exists (os.umask is process-wide).
UMASK = _umask()
FILE_MODE = 0o666 & ~UMASK
DIR_MODE = 0o777 & ~UMASK


def fsync_dir(path: Path) -> None:
    """Make a rename inside `path` durable (best effort: some filesystems refuse to fsync a directory)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


_MAX_LINKS = 40  # the kernel's own limit on the symlinks one path resolution follows (ELOOP beyond)


def _links_followed(path: Path) -> Iterator[tuple[Path, os.stat_result, os.stat_result]]:
    """Each symlink that resolving `path` follows, in order, with its own lstat and its directory's stat:
    every component (`/tmp/d/out.png` follows a link at `/tmp/d` as well as one at `out.png`), and the
    links a link's target goes through. What does not exist (yet) ends nothing: the rest is created."""
    pending = list(reversed(Path(os.path.join(os.getcwd(), path)).parts))
    here, hops = Path("/"), 0
    while pending:
        part = pending.pop()
        if part in ("/", "", "."):
            continue
        if part == "..":
            here = here.parent
            continue
        step = here / part
        try:
            st = os.lstat(step)
        except OSError:  # not there, or not a directory: the write says why, no link is followed here
            here = step
            continue
        if not stat.S_ISLNK(st.st_mode):
            here = step
            continue
        hops += 1
        if hops > _MAX_LINKS:
            return  # a loop: write_target says so
        yield step, st, os.stat(here)
        target = Path(os.readlink(step))
        if target.is_absolute():
            here = Path("/")
        pending.extend(reversed(target.parts))


def refuse_planted_links(path: str | Path) -> None:
    """Refuse a write that would follow a symlink another user planted in a shared directory (a sticky,
    world-writable one: /tmp). Whoever can write in /tmp can make `/tmp/out.png` point at a file of yours
    (or root's) and have your next `--png /tmp/out.png` replace it. Linux's fs.protected_symlinks refuses
    to follow such a link; it is off on some hosts (0 in this container), so the rule is ours as well, the
    kernel's: a link in a sticky world-writable directory is followed only if its owner is the writer or
    the directory's owner."""
    me = os.geteuid()
    for link, own, folder in _links_followed(Path(path)):
        shared = folder.st_mode & (stat.S_ISVTX | stat.S_IWOTH) == stat.S_ISVTX | stat.S_IWOTH
        if shared and own.st_uid not in (me, folder.st_uid):
            raise UserError(f"{path}: refusing to write through {link}, a symlink owned by uid {own.st_uid} in the "
                            f"shared directory {link.parent} (sticky, world-writable: another user's link there "
                            f"can redirect a write; fs.protected_symlinks refuses it too)")


def write_target(path: str | Path) -> Path:
    """Where a write to `path` lands: through a symlink to the file it names (renaming over the link would
    replace the link with a file and leave its target stale, which an editor would not do); a dangling
    link creates the file it names; a symlink loop is refused, and so is a link another user planted in a
    shared directory (`refuse_planted_links`)."""
    path = Path(path)
    refuse_planted_links(path)
    if not path.is_symlink():
        return path
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UserError(f"{path}: a symlink loop: nothing can be written through it") from None
    return Path(os.path.realpath(path))


_NOT_A_FILE = ((stat.S_ISFIFO, "a pipe (FIFO)"), (stat.S_ISCHR, "a character device"),
               (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def refuse_stream(path: str | Path, what: str) -> None:
    """Refuse an output that is not a file: `-`, a FIFO, a terminal, a device or a socket, also through a
    link (`/dev/stdout` names the pipe or terminal of the shell). Why: every output here is written to a
    temp file and renamed over its name (and an MCAP writer asks its file for offsets), so the rename replaced the FIFO or
    the device node with a file (root's `--png /dev/null` replaced /dev/null) and a reader of the pipe got
    nothing; `/dev/stdout` failed as "No such file or directory"."""
    if str(path) == "-":
        raise UserError(f"-: the {what} is written to a file, not to stdout: give a file name (./- for one named '-')")
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # not there (yet), or a dangling link: a file is created
    for test, kind in _NOT_A_FILE:
        if test(mode):
            raise UserError(f"{path}: is {kind}, not a file: the {what} is written to a file and renamed into "
                            f"place, which a pipe, terminal or device cannot take; give a file name")


def refuse_directory_name(path: str | Path) -> None:
    """`-` where a directory is asked for: a user meaning stdout got a directory named `-`."""
    if str(path) == "-":
        raise UserError("-: a directory is needed here, not stdout (./- for a directory named '-')")


def check_writable(path: str | Path, what: str) -> None:
    """Refuse, before any work, a `path` that the work's result could not be written to: a temp file is
    made and removed in its directory (or the nearest one that exists), which is what the final
    atomic write will need. Permission bits alone do not tell (root in /proc). Not a file at all (a pipe,
    a device, `-`): `refuse_stream`."""
    refuse_stream(path, what)
    target = write_target(path)
    if target.is_dir():
        raise UserError(f"{path}: is a directory, not {a_or_an(what)}")
    parent = target.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():  # `--png notes.txt/x.png`: the write would fail only after all the work
        raise UserError(f"{path}: cannot write the {what} there ({parent}: Not a directory)")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".dyret-probe.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise UserError(f"{path}: cannot write the {what} there ({exc.strerror})") from None
    os.close(fd)
    os.unlink(tmp)


RERUN_MAGIC = b"RRF"  # every .rrd starts with it (RRF2 since rerun 0.16)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"  # the PNG signature (ISO/IEC 15948, 5.2): what every --png replaces


def check_output(path: str | Path, what: str, magic: bytes | None = None, inputs: tuple[Path, ...] = ()) -> None:
    """Refuse an output that would destroy something, before any work: a file being read or written
    (`replay LOG --rrd LOG` replaced the log with its own recording, `run --log D --rrd D/run.mcap` the
    log it had just written), or an existing file that is not one of
    ours (`magic`: an `--rrd` over an earlier run's run.mcap). An output of the same kind is replaced, as
    a re-run expects; a place that cannot be written is refused (`check_writable`)."""
    target = write_target(path)
    for src in inputs:  # by name too: the run's own log may not exist yet, and the rename comes last
        same = os.path.realpath(target) == os.path.realpath(src)
        with contextlib.suppress(OSError):
            same = same or (target.exists() and os.path.samefile(target, src))
        if same:
            raise UserError(f"{path}: is the log this command reads or writes ({src}): give the {what} another name")
    if magic is not None and target.is_file():
        try:
            with open(target, "rb") as fh:
                head = fh.read(len(magic))
        except OSError as exc:
            raise UserError(f"{path}: cannot check what it holds ({exc.strerror})") from None
        if head != magic:
            raise UserError(f"{path}: exists and is not {a_or_an(what)}: refusing to overwrite it")
    check_writable(path, what)


def _temp_in(path: Path, suffix: str = ".tmp") -> tuple[int, str]:
    """A temp file beside `path`; an error names `path`, the file the user asked for, not the temp name."""
    try:
        return tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def _landing(path: str | Path, follow_links: bool) -> Path:
    """The file an atomic write renames over, its directory made: through the user's own symlink with
    `follow_links`, else the link itself is replaced; the directories on the way never through another
    user's link in a shared directory (`refuse_planted_links`)."""
    if follow_links:  # a name the user gave: never renamed over a pipe or a device node
        refuse_stream(path, "file")
        path = write_target(path)
    else:
        path = Path(path)
        refuse_planted_links(path.parent)
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def atomic_write_bytes(path: str | Path, data: bytes, follow_links: bool = False) -> None:
    """Write through a temporary file, fsync and rename: a reader (or a crash) sees the old file or the
    new one, never a truncated mix. `follow_links` for a file the user named (`--adaptation FILE`, an
    `--rrd`): a symlink is written through (`write_target`). Not for the files a command keeps in its
    own directories: a link planted there (a shared /tmp) must not redirect a write elsewhere, so it is
    replaced."""
    path = _landing(path, follow_links)
    fd, tmp = _temp_in(path)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def atomic_write_text(path: str | Path, text: str, follow_links: bool = False) -> None:
    """`atomic_write_bytes` for UTF-8 text."""
    atomic_write_bytes(path, text.encode("utf-8"), follow_links)


@contextlib.contextmanager
def atomic_path(path: str | Path, follow_links: bool = False) -> Iterator[Path]:
    """For writers that want a file name (savefig, np.savez): write to the yielded temp path; it is
    fsynced and renamed over `path` when the block ends without error (`follow_links`: as
    `atomic_write_bytes`)."""
    path = _landing(path, follow_links)
    fd, tmp = _temp_in(path, path.suffix)  # np.savez appends .npz to a name without it
    os.fchmod(fd, FILE_MODE)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise
    fsync_dir(path.parent)


LOCK_FILE = ".lock"


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


@contextlib.contextmanager
def exclusive_lock(path: Path, what: str) -> Iterator[Path]:
    """Hold an exclusive advisory lock on directory `path` for the block (created if missing).

    Two writers on one directory (two `dyret evolve --out`, two Recorders) would interleave their files;
    the second one fails at once instead, before it writes anything. `flock` is released by the kernel when
    the process dies, so a killed run never leaves a stale lock behind (the lock file of a killed run stays:
    it is empty and harmless; a block that ends, however it ends, removes it). Yields the lock file's path."""
    path = Path(path)
    refuse_directory_name(path)
    refuse_planted_links(path)  # `--out /tmp/evo`, another user's link to a directory of yours
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file, a pipe, `/dev/stdout`: it said "cannot lock ... (File exists)"
        raise UserError(f"{path}: not a directory (a directory is needed here)") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot lock the {what} ({exc.strerror})") from None
    with _flocked(path / LOCK_FILE, path, what) as lock:
        yield lock


@contextlib.contextmanager
def exclusive_file_lock(path: str | Path, what: str) -> Iterator[Path]:
    """`exclusive_lock` for one file that is read at the start of a run and replaced at its end (the
    adaptation file): the lock is a hidden file beside it, `.NAME.lock`, because the file itself is
    replaced by a rename (`atomic_write_bytes`) and a lock on its old inode would not stop a run that opens
    the new one. Taken on the file a write lands on (`write_target`), so two names of one file (a symlink)
    are one lock. Yields the lock file's path."""
    target = write_target(path)
    # a file in a directory still to be made (`--adaptation learned/robot.json`): made now, as the save would
    # make it (the lock beside it failed as "No such file or directory" after the file was accepted)
    with contextlib.suppress(OSError):  # a directory that cannot be made: the lock's open says why
        target.parent.mkdir(parents=True, exist_ok=True)
    with _flocked(target.parent / f".{target.name}.lock", Path(path), what) as lock:
        yield lock


@contextlib.contextmanager
def _flocked(lock: Path, shown: Path, what: str) -> Iterator[Path]:
    """The one lock of the project: `flock(LOCK_EX | LOCK_NB)` on `lock`, refused in one line naming `shown`."""
    try:  # never through a link: a lock file is ours and a plain file (a planted one had O_CREAT make its target)
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, FILE_MODE)
    except OSError as exc:
        if os.path.islink(lock):  # ELOOP, or EACCES for another user's link in a sticky directory
            raise UserError(f"{shown}: cannot lock the {what}: its lock file {lock} is a symlink (a lock file is "
                            f"never one: remove it)") from None
        raise UserError(f"{shown}: cannot lock the {what} ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(f"{shown}: {what} is in use by another process (lock {lock})") from None
        if not _same_file(fd, lock):  # its holder removed it between our open and our flock: it was in use
            raise UserError(f"{shown}: {what} is in use by another process (lock {lock})")
        try:
            yield lock
        finally:
            # removed while still held: a finished directory does not look in use, and a writer that
            # opened the old file meanwhile fails its non-blocking lock as it would have anyway
            with contextlib.suppress(OSError):
                lock.unlink()
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
