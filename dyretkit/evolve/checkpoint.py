"""Resume state of a run (RUN_DIR/checkpoint/): the archive's elites as an .npz of plain arrays and the loop
state (generation, evaluations, stage, emitter RNG, metric history) as JSON. No pickle anywhere.

Order of writes makes a kill at any instant safe: the new archive file (named by generation) first, then
state.json (atomic rename) that names it, then the old archive file is removed. state.json therefore always
names a complete archive file.
"""

from __future__ import annotations

import json
import re
import zipfile
import zlib
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path, atomic_write_text
from dyretkit.userdata import printable, read_json, shown

ELITE_FIELDS = ("index", "solution", "objective", "measures", "normalized_fitness", "fallen", "time_upright",
                "origin", "speed_std", "turn_rate_std", "fall_rate", "scenarios")
# fields a checkpoint of an earlier version lacks: a single-scenario label
_DEFAULTS = {"speed_std": 0.0, "turn_rate_std": 0.0, "fall_rate": None, "scenarios": 1}
STATE = "state.json"


def save_checkpoint(run_dir: Path, elites: dict[str, np.ndarray], state: dict) -> None:
    """The run's resumable state after a generation: the elites (npz) and the loop state (JSON), each written
    atomically, the JSON last so it never names an archive file that is not there; older archives are
    removed after."""
    ck = Path(run_dir) / "checkpoint"
    ck.mkdir(parents=True, exist_ok=True)
    name = f"archive_g{int(state['generation']):05d}.npz"
    with atomic_path(ck / name) as tmp, open(tmp, "wb") as fh:
        # numpy's stub types every **key as a possible `allow_pickle: bool`; ours are ELITE_FIELDS
        np.savez(fh, **{k: np.asarray(elites[k]) for k in ELITE_FIELDS})  # type: ignore[arg-type]
    atomic_write_text(ck / STATE, json.dumps({**state, "archive_file": name}, indent=1))
    for old in ck.glob("archive_g*.npz"):
        if old.name != name:
            old.unlink(missing_ok=True)


ARCHIVE_RE = re.compile(r"\Aarchive_g[0-9]{5,12}\.npz\Z")  # what save_checkpoint names; never a path
_STATE_TYPES: dict[str, type | tuple[type, ...]] = {"generation": int, "done": int, "stage": int, "rng": dict, "rows": list, "upgrades": list,
                "elapsed_s": (int, float), "archive_file": str}


def load_checkpoint(run_dir: Path) -> tuple[dict[str, np.ndarray], dict] | None:
    """The last checkpoint, or None if there is none; a truncated, bit-flipped or edited one is one line
    (state.json is read through userdata.read_json, the archive's zip CRCs catch flipped bytes)."""
    ck = Path(run_dir) / "checkpoint"
    if not (ck / STATE).is_file():
        return None
    state = read_json(ck / STATE, "checkpoint state")
    if not isinstance(state, dict):
        raise UserError(f"{ck / STATE}: expected a JSON object (corrupt checkpoint)")
    for key, kind in _STATE_TYPES.items():
        v = state.get(key)
        if isinstance(v, bool) or not isinstance(v, kind):
            raise UserError(f"{ck / STATE}: '{key}' missing or not a {getattr(kind, '__name__', 'number')} "
                            "(corrupt checkpoint)")
    if not ARCHIVE_RE.match(state["archive_file"]):
        raise UserError(f"{ck / STATE}: archive_file {shown(state['archive_file'])!r} is not a checkpoint "
                        "archive name (corrupt checkpoint)")
    try:
        with np.load(ck / state["archive_file"], allow_pickle=False) as z:
            elites = {k: z[k] for k in ELITE_FIELDS if k in z.files or k not in _DEFAULTS}
        n = len(elites["index"])
        for k, v in _DEFAULTS.items():
            if k not in elites:
                elites[k] = (elites["fallen"].astype(np.float64) if v is None
                             else np.full(n, v, dtype=np.int32 if k == "scenarios" else np.float64))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise UserError(f"{ck}: unreadable checkpoint ({exc.__class__.__name__}: {printable(str(exc), 120)})") from None
    return elites, state
