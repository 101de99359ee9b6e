"""Where the folders that ship beside the package are: models/, primitives/, sim/, firmware_iface/.

A source checkout (and `pip install -e`) reads the repository's own folders, so an edit there is what
runs. A wheel cannot carry top-level folders, so `setup.py` copies them into `dyretkit/_shipped/` at
build time and an installed package reads those. An environment variable, where one is named, overrides
both (a model or a library kept elsewhere).
"""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
REPO = _PACKAGE.parent
SHIPPED = _PACKAGE / "_shipped"
ENV = {"models": "DYRET_MODELS", "primitives": "DYRET_PRIMITIVES", "firmware_iface": "DYRET_FIRMWARE_IFACE"}
FOLDERS = ("models", "primitives", "sim", "firmware_iface")


def resource_dir(name: str) -> Path:
    """The folder `name` (one of FOLDERS) as this installation has it: environment variable, else the
    checkout's own folder, else the wheel's copy under dyretkit/_shipped/."""
    if name not in FOLDERS:
        raise ValueError(f"unknown resource folder {name!r}")
    env = os.environ.get(ENV.get(name, ""))
    if env:
        return Path(env)
    checkout = REPO / name
    if checkout.is_dir() and (REPO / "pyproject.toml").is_file():
        return checkout
    return SHIPPED / name


OUTSIDE = "..."  # stands for "a folder outside the repository and the working directory" in a recorded path


def portable_path(path: str | os.PathLike[str], base: Path | None = None) -> str:
    """A path as a product file or a run record stores it: relative to `base` (a run directory) or the
    repository or the working directory when it lies below one, else `.../NAME`, its last component (the
    run's id for a run directory). A machine's folder layout is not provenance (issue 26), and a file
    shipped with the repository must not carry one."""
    text = os.fspath(path)
    p = Path(text)
    if not p.is_absolute():
        return text
    p = Path(os.path.normpath(p))
    for root in (base, REPO, Path.cwd()):
        if root is None:
            continue
        try:
            return p.relative_to(Path(os.path.normpath(Path(root).resolve()))).as_posix() or "."
        except ValueError:
            continue
    return f"{OUTSIDE}/{p.name}" if p.name else OUTSIDE


def portable_command(argv: list[str]) -> str:
    """A command line as a record stores it (`shlex.join`): the program as its name, and every argument
    that is an absolute path, alone or after `--flag=`, through `portable_path`."""
    import shlex

    def word(w: str) -> str:
        flag, eq, value = w.partition("=")
        if eq and flag.startswith("-") and value.startswith("/"):
            return f"{flag}={portable_path(value)}"
        return portable_path(w) if w.startswith("/") else w

    if not argv:
        return ""
    return shlex.join([Path(argv[0]).name, *(word(w) for w in argv[1:])])
