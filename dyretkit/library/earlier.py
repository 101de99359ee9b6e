"""Earlier elites: second choices for a cell whose final elite does not pass export's filters.

MAP-Elites keeps one gait per cell, and certification (`--certify`) then drops the cells whose elite left
its label under the suite: on the runs here most of the grid (docs/robustness.md, "Certification"). The
snapshots a run writes (`dyret evolve --snapshot-every G`, and at every upgrade) still hold the gaits those
cells had before: each labelled by the same evaluation as the final elite, so a library built from them
re-simulates exactly like one built from the final archive. `--fallback K` offers each empty cell its K
newest distinct earlier elites in turn (newest first: an elite is replaced only by a fitter one, so under
the run's fitness the newest earlier elite is the best second choice), each through every filter again.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import fields
from pathlib import Path

import numpy as np

from dyretkit.evolve.rundir import ArchiveSnapshot, load_archive

SNAPSHOT_RE = re.compile(r"\Agen_(\d{5,})\.npz\Z")


def take(snap: ArchiveSnapshot, rows: np.ndarray) -> ArchiveSnapshot:
    """The snapshot's `rows`, in that order (every field, optional ones included)."""
    rows = np.asarray(rows, dtype=np.int64)
    return ArchiveSnapshot(**{f.name: np.asarray(getattr(snap, f.name))[rows] for f in fields(ArchiveSnapshot)})


def concat(parts: list[ArchiveSnapshot]) -> ArchiveSnapshot:
    """The rows of several snapshots, one after another. Snapshots of different stages hold genes of
    different widths (a Simple stage's 3, a Complex stage's 12): the genes are padded with NaN to the widest,
    since a library is built from the phenotype (`params`) and such a combination is never saved."""
    width = max(np.asarray(p.genes).shape[1] for p in parts)

    def genes(p: ArchiveSnapshot) -> np.ndarray:
        g = np.asarray(p.genes, dtype=np.float64)
        return np.pad(g, ((0, 0), (0, width - g.shape[1])), constant_values=np.nan)

    return ArchiveSnapshot(**{f.name: np.concatenate([genes(p) if f.name == "genes" else np.asarray(getattr(p, f.name))
                                                      for p in parts]) for f in fields(ArchiveSnapshot)})


def _genome_key(params: np.ndarray) -> bytes:
    return hashlib.sha256(np.ascontiguousarray(params, dtype=np.float64).tobytes()).digest()


def snapshot_files(run_dir: Path) -> list[Path]:
    """The run's snapshot archives, newest generation first (names the run wrote; anything else is
    ignored)."""
    found = []
    for p in (run_dir / "snapshots").glob("gen_*.npz"):  # no such directory: nothing
        m = SNAPSHOT_RE.match(p.name)
        if m:
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found, reverse=True)]


def earlier_rounds(run_dir: Path, final: ArchiveSnapshot, depth: int) -> list[ArchiveSnapshot]:
    """Up to `depth` rounds of second choices: round r holds, for each cell, its (r+1)-th newest distinct
    upright earlier elite (not the final elite's genome), at most one per cell."""
    if depth <= 0:
        return []
    seen: dict[int, set[bytes]] = {int(c): {_genome_key(p)} for c, p in zip(final.index, final.params, strict=True)}
    per_cell: dict[int, list[tuple[ArchiveSnapshot, int]]] = {}
    for path in snapshot_files(run_dir):
        snap = load_archive(path)
        for row in np.flatnonzero(~np.asarray(snap.fallen, dtype=bool)):
            cell = int(snap.index[row])
            key = _genome_key(snap.params[row])
            if key in seen.setdefault(cell, set()):
                continue
            seen[cell].add(key)
            per_cell.setdefault(cell, []).append((snap, int(row)))
    rounds = []
    for r in range(depth):
        picks = [(cell, c[r]) for cell, c in sorted(per_cell.items()) if len(c) > r]
        if not picks:
            break
        rounds.append(concat([take(s, np.array([row])) for _, (s, row) in picks]))
    return rounds
