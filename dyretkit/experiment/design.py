"""What an experiment is: configurations x repetitions, each with its recorded seed and run directory.

Seeds come from a base seed and (config, repetition) through a hash, not a counter, so adding a configuration
or more repetitions later never changes the seed of a run that already exists.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from dyretkit import __version__
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_write_text
from dyretkit.userdata import read_json

EXPERIMENT_FILE = "experiment.json"
# what experiment.json records; all but configs and reps must match when a directory is reopened
_FIXED = ("configs", "reps", "seed", "evals", "init", "snapshot_every")
_GROWABLE_NOT = ("seed", "evals", "init", "snapshot_every")


def run_seed(base: int, config: str, rep: int) -> int:
    """A run's seed from the experiment seed, configuration and repetition: a hash, so adding a
    configuration or a repetition never changes the seeds of the runs already made."""

    digest = hashlib.sha256(f"dyret-experiment:{base}:{config}:{rep}".encode()).digest()
    return int.from_bytes(digest[:4], "big") % (2**31 - 1)


def config_key(config: str) -> str:
    """The name a run directory carries: the config name, or a config file's stem."""
    return Path(config).stem if config.endswith((".yaml", ".yml")) else config


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment: its directory name, configuration, repetition and seed."""

    name: str  # <config>-rep<NN>, also the run directory under runs/
    config: str  # as given on the command line (a name or a path)
    key: str  # config_key(config): the label in tables and figures
    rep: int  # 1-based
    seed: int


@dataclass
class Experiment:
    """The experiment as written to experiment.json: configurations x repetitions with derived seeds, so a
    resumed or repeated invocation runs exactly the same set of runs."""

    configs: list[str]
    reps: int
    seed: int
    evals: int | None  # None: each config's own budget
    init: int | None
    snapshot_every: int
    command_lines: list[str] = field(default_factory=list)
    toolkit_version: str = __version__

    def runs(self) -> list[RunSpec]:
        """Every run of the design, with its directory name and seed; refuses two configurations that would
        share run directories."""
        keys = [config_key(c) for c in self.configs]
        dup = {k for k in keys if keys.count(k) > 1}
        if dup:
            raise UserError(f"--configs: two configurations share the name {', '.join(sorted(dup))}")
        return [RunSpec(f"{k}-rep{r:02d}", c, k, r, run_seed(self.seed, k, r))
                for c, k in zip(self.configs, keys, strict=True) for r in range(1, self.reps + 1)]

    def to_dict(self) -> dict:
        """The design as JSON data, with each run's seed and directory spelled out so the file alone says how
        to redo one run."""
        doc = asdict(self)
        doc["runs"] = [asdict(r) | {"dir": f"runs/{r.name}"} for r in self.runs()]
        return doc

    def save(self, out: Path, extra: dict | None = None) -> None:
        """Record the design (and `extra`, such as the budgets) in the output directory, atomically, so a
        resumed or reported experiment reads exactly what was run."""
        atomic_write_text(Path(out) / EXPERIMENT_FILE, json.dumps(self.to_dict() | (extra or {}), indent=2) + "\n")

    @classmethod
    def load(cls, out: Path) -> Experiment:
        """The experiment recorded in an output directory, refused in one line when the file is missing or
        unreadable: resuming must run the same design, not a new one."""
        path = Path(out) / EXPERIMENT_FILE
        if not path.exists() and not path.is_symlink():
            raise UserError(f"{path}: not found (not an experiment directory)")
        doc = read_json(path, "experiment file")  # bounded: a FIFO, 10^5 brackets or 200 MB are one line
        try:
            return cls(**{k: doc[k] for k in (*_FIXED, "command_lines", "toolkit_version")})
        except (ValueError, KeyError, TypeError) as exc:
            raise UserError(f"{path}: unreadable experiment file ({exc.__class__.__name__}: {exc})") from None

    def mismatch(self, other: Experiment) -> list[str]:
        """Why this experiment cannot continue `other` (the one in the directory); empty if it can. It may
        grow: more repetitions, more configurations (existing runs keep their seeds); nothing else may change."""
        out = [f"{k}: {getattr(other, k)!r} in the directory, {getattr(self, k)!r} asked"
               for k in _GROWABLE_NOT if getattr(self, k) != getattr(other, k)]
        dropped = [c for c in other.configs if c not in self.configs]
        if dropped:
            out.append(f"configs: {', '.join(dropped)} in the directory but not asked (configurations may be "
                       "added, not removed)")
        if self.reps < other.reps:
            out.append(f"reps: {other.reps} in the directory, {self.reps} asked (repetitions may be added, not "
                       "removed)")
        return out
