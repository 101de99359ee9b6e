"""The archive as it is kept in a run directory: an .npz of plain arrays, loaded with
allow_pickle=False, so a run directory handed over by someone else cannot execute code.

Contract between `dyret evolve` (writer) and `dyret export` (reader); docs/evolve.md describes it.
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path
from dyretkit.userdata import printable


@dataclass
class ArchiveSnapshot:
    """Every elite of a grid archive, one row each."""

    index: np.ndarray  # (n,) int: cell index in the grid (row-major over turn rate x speed)
    genes: np.ndarray  # (n, k) float: genes in the layout of the stage the run was in
    params: np.ndarray  # (n, 5, 12) float: the full gait parameters (the phenotype)
    fitness: np.ndarray  # (n,)
    normalized_fitness: np.ndarray  # (n,)
    time_upright: np.ndarray  # (n,)
    fallen: np.ndarray  # (n,) bool
    turn_rate: np.ndarray  # (n,)
    speed: np.ndarray  # (n,)
    layout: np.ndarray  # (n,) str: the layout each elite was evaluated in
    # robust labels (docs/evaluation.md); archives written before them load as single-scenario labels
    speed_std: np.ndarray | None = None  # (n,) m/s
    turn_rate_std: np.ndarray | None = None  # (n,) rad/s
    fall_rate: np.ndarray | None = None  # (n,)
    scenarios: np.ndarray | None = None  # (n,) int

    def __post_init__(self) -> None:
        n = len(self.index)
        for name, value in (("speed_std", 0.0), ("turn_rate_std", 0.0), ("scenarios", 1)):
            if getattr(self, name) is None:
                setattr(self, name, np.full(n, value, dtype=np.int64 if name == "scenarios" else np.float64))
        if self.fall_rate is None:
            self.fall_rate = np.asarray(self.fallen, dtype=np.float64).copy()

    def __len__(self) -> int:
        return len(self.index)


_DTYPES = {"index": np.int64, "fallen": np.bool_, "scenarios": np.int64}
OPTIONAL = ("speed_std", "turn_rate_std", "fall_rate", "scenarios")


def save_archive(path: str | Path, snap: ArchiveSnapshot) -> None:
    """Write a snapshot as one compressed npz, atomically: a run killed while saving leaves the previous
    archive readable."""
    arrays = {f.name: np.asarray(getattr(snap, f.name)) for f in fields(ArchiveSnapshot)}
    arrays["layout"] = arrays["layout"].astype("U32")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        # numpy's stub types every **key as a possible `allow_pickle: bool`; ours are the snapshot's fields
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]


def load_archive(path: str | Path) -> ArchiveSnapshot:
    """The archive in `path`, or one line saying why not: a truncated or bit-flipped file (zip CRCs catch
    flipped data), missing fields, wrong shapes or types."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: archive not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [f.name for f in fields(ArchiveSnapshot) if f.name not in z.files and f.name not in OPTIONAL]
            if missing:
                raise UserError(f"{path}: archive lacks {', '.join(missing)}")
            values = {f.name: z[f.name] for f in fields(ArchiveSnapshot) if f.name in z.files}
    except UserError:
        raise
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        raise UserError(f"{path}: not a readable archive, truncated or corrupt "
                        f"({exc.__class__.__name__}: {printable(str(exc), 120)})") from None
    n = len(values["index"]) if values["index"].ndim else -1
    for name, v in values.items():
        if v.ndim == 0 or len(v) != n:
            raise UserError(f"{path}: field '{name}' has shape {v.shape}, expected {n} rows")
        want = "U" if name == "layout" else "biuf"
        if v.dtype.kind not in want:
            raise UserError(f"{path}: field '{name}' has dtype {v.dtype}, expected {'text' if want == 'U' else 'numbers'}")
    if values["params"].shape[1:] != (5, 12):
        raise UserError(f"{path}: params must be (n, 5, 12)")
    for name, dt in _DTYPES.items():
        if name in values:
            values[name] = values[name].astype(dt)
    return ArchiveSnapshot(**values)
