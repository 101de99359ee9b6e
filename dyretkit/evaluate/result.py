"""What an evaluation returns, as arrays over a batch (one row per genome)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

_INTS = ("steps", "scenarios")


@dataclass
class EvalResult:
    """One batch's verdicts, one array entry per genome in the order given: what MAP-Elites is told and what a
    library records for each primitive."""

    fitness: np.ndarray  # eq. 1: T_i, plus stability if not fallen
    normalized_fitness: np.ndarray  # (fitness - T_i) / C, 0 for a fallen gait
    fallen: np.ndarray  # bool
    time_upright: np.ndarray  # T_i, s
    turn_rate: np.ndarray  # eq. 3, rad/s
    speed: np.ndarray  # eq. 4, m/s along the body's heading
    sm: np.ndarray  # squared magnitude of the x, y angular momentum, mean over samples
    steps: np.ndarray  # physics steps simulated (early termination makes falls cheaper)
    # robust evaluation (dyretkit.evaluate.robust); a single-scenario evaluation has 0, 0, its own 0/1, 1
    speed_std: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__; spread of the forward speed across the scenarios that stayed up, m/s
    turn_rate_std: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__; same for the turn rate, rad/s
    fall_rate: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__; share of the scenarios that fell (before the verdict)
    scenarios: np.ndarray = None  # type: ignore[assignment]  # filled in __post_init__; int: how many scenarios the label rests on

    def __post_init__(self) -> None:
        n = len(self.fitness)
        if self.speed_std is None:
            self.speed_std = np.zeros(n)
        if self.turn_rate_std is None:
            self.turn_rate_std = np.zeros(n)
        if self.fall_rate is None:
            self.fall_rate = np.asarray(self.fallen, dtype=np.float64).copy()
        if self.scenarios is None:
            self.scenarios = np.ones(n, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.fitness)

    @classmethod
    def concat(cls, parts: list[EvalResult]) -> EvalResult:
        """One result from results of consecutive batches, in order: workers and Dask slices each return a
        part, and the archive needs the batch whole."""
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)})

    def take(self, rows: np.ndarray) -> EvalResult:
        """The given rows, as a result of their own."""
        return EvalResult(**{f.name: np.asarray(getattr(self, f.name))[rows] for f in fields(self)})

    def with_rows(self, rows: np.ndarray, other: EvalResult) -> EvalResult:
        """A copy with `rows` replaced by `other`'s rows, in order."""
        out = {}
        for f in fields(self):
            v = np.array(getattr(self, f.name), copy=True)
            v[rows] = getattr(other, f.name)
            out[f.name] = v
        return EvalResult(**out)

    def row(self, i: int) -> dict:
        """Row `i` as plain Python values (bool, int, float), ready for JSON: numpy scalars do not
        serialise."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)[i]
            out[f.name] = bool(v) if f.name == "fallen" else (int(v) if f.name in _INTS else float(v))
        return out

    def measures(self) -> np.ndarray:
        """(n, 2) descriptors in archive order: turn rate (x), speed (y)."""
        return np.stack([self.turn_rate, self.speed], axis=1)
