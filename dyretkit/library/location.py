"""Where libraries live, and how a command-line argument names one. Kept apart from the loader (which
imports MuJoCo through the model hash) so that building `dyret --help` and its defaults stays cheap."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from dyretkit.errors import UserError
from dyretkit.resources import resource_dir

if TYPE_CHECKING:
    from dyretkit.library.primitive import PrimitiveLibrary

DEFAULT_LIBRARY = "dyret-default"


def primitives_dir() -> Path:
    """primitives/ (override with DYRET_PRIMITIVES; dyretkit.resources)."""
    return resource_dir("primitives")


def library_argument(text: str | Path) -> Path:
    """A library argument as the user meant it: an existing path wins; otherwise a bare name such as
    `dyret-default` is a library under primitives/, so it works from any directory, as the default does.
    Anything else is returned unchanged, for the loader to report as missing."""
    path = Path(text)
    if path.exists() or len(path.parts) != 1:
        return path
    shipped = primitives_dir() / path
    return shipped if shipped.is_dir() else path


def refuse_inside(lib: PrimitiveLibrary, out: str | Path) -> Path:
    """A figure goes anywhere but into the library: an untracked file there would invalidate it."""
    out = Path(out)
    try:
        where = out.resolve()
    except (OSError, RuntimeError):  # a symlink loop (RuntimeError before Python 3.13)
        raise UserError(f"{out}: a symlink loop: nothing can be written through it") from None
    if lib.path is not None and where.is_relative_to(Path(lib.path).resolve()):
        raise UserError(f"{out}: never write inside the library directory (its checksums must stay valid)")
    return out
