"""Reading a Rerun recording back, for the tests that check what a command drew. No tests here."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

from rerun.chunk import RrdReader


def rrd_rows(path: str | Path) -> tuple[Counter, dict[str, list]]:
    """Rows per entity path, and each entity's chunks in file order, of the recording at `path`."""
    rows: Counter = Counter()
    chunks: dict[str, list] = {}
    for ch in RrdReader(path).stream().to_chunks():
        rows[str(ch.entity_path)] += ch.num_rows
        chunks.setdefault(str(ch.entity_path), []).append(ch)
    return rows, chunks
