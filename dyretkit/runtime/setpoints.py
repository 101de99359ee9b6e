"""Setpoints from primitives on one gait clock, with cross-fades so that no joint jumps.

The output is always a weighted mix of sources: a primitive (the shared spline, `dyretkit.gait.setpoints`,
evaluated at the gait clock) or a fixed pose (the measured pose when starting, the rest pose when
stopping). A switch, start or stop is a linear cross-fade from the current mix to a new source. A switch
in the middle of a fade freezes the current weights as the new starting mix, so chattering commands
never build up a chain of fades.

The gait clock is a phase fraction in [0, 1): primitives with different periods are evaluated at the
same fraction of their own period (t = phase * period), and the clock advances at the mix's weighted
period, so a switch keeps the gait phase.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np

from dyretkit.gait.spline import PERIOD, columns, one_of_columns, one_of_rows, setpoints
from dyretkit.library.primitive import Primitive

MAX_SOURCES = 4  # a mix keeps at most this many sources (the smallest weights are dropped)
_FLOAT64 = np.dtype(np.float64)


@dataclass(frozen=True)
class Source:
    """A primitive or a fixed pose (exactly one of them)."""

    primitive: Primitive | None = None
    pose: np.ndarray | None = None
    label: str = ""
    offset: np.ndarray | None = None  # added to a primitive's setpoints: the levelled stance (stance.py)

    @property
    def period(self) -> float | None:
        """The primitive's gait period (its slowest joint's); None for a pose, which has no clock."""
        # read from the primitive every time, not cached: a library value that goes bad mid-walk must reach
        # the gait clock and fault the tick (tests/test_runtime_boundary.py)
        if self.primitive is None:
            return None
        return _period_s(self.primitive)

    def at(self, phase: float) -> np.ndarray:
        """The setpoints at gait phase `phase`: a pose is the same at every phase."""
        if self.primitive is not None:
            out = setpoints(self.primitive.params, phase * _period_s(self.primitive))
            return out if self.offset is None else out + self.offset
        assert self.pose is not None, "a Source holds a primitive or a pose"  # primitive_source/pose_source
        return self.pose

    def values(self, phase: float) -> list[float]:
        """`at` as plain floats, the same operations (the tick's mix is summed in floats: on 12 joints
        numpy's per-call overhead is most of the cost). The period and the spline come from one reading
        of the primitive's parameters, every call (`period`)."""
        return self.read(phase)[0]

    def read(self, phase: float) -> tuple[list[float], float | None | bool]:
        """`values`, and the `period` that reading gave (`period`'s value; False where the reading did not
        give it: read it afresh)."""
        p = self.primitive
        if p is None:
            assert self.pose is not None, "a Source holds a primitive or a pose"
            return self.pose.tolist(), None
        params = p.params
        # one float64 (5, J) parameter set (`is`: numpy's float64 dtype is one object; any other takes `at`)
        if not (type(params) is np.ndarray and params.dtype is _FLOAT64 and params.ndim == 2 and len(params) == 5):
            return self.at(phase).tolist(), False  # not one float64 parameter set: the vectorised path's handling
        rows, period, cols = _spline(params)
        t = phase * period
        out = None
        if cols is not None:  # every duty in (0, 1); a non-finite cycle phase or a zero period: one_of_rows's way
            with contextlib.suppress(ArithmeticError, ValueError):
                out = one_of_columns(cols, t)
        if out is None:
            try:
                out = one_of_rows(rows, t)
            except ZeroDivisionError:  # a zero period: numpy's inf/nan
                return self.at(phase).tolist(), False
        if self.offset is not None:
            out = [a + b for a, b in zip(out, self.offset.tolist(), strict=True)]
        return out, period


# A primitive's parameters as the tick reads them (their rows as floats, the period, the columns), by their
# contents: a library value changed mid-walk is a new key, read afresh that very tick (the period too:
# tests/test_runtime_boundary.py), and the same gait read again costs a dictionary look-up, not a conversion.
_SPLINES: dict[bytes, tuple[list[list[float]], float, list | None]] = {}
_SPLINES_KEPT = 512  # a library's gaits (338 in 4.0.0) and more; beyond it the memo starts afresh


def _spline(params: np.ndarray) -> tuple[list[list[float]], float, list | None]:
    """(rows, period, columns) of one float64 (5, J) parameter set, from the memo by its bytes."""
    key = params.tobytes()
    hit = _SPLINES.get(key)
    if hit is None:
        if len(_SPLINES) >= _SPLINES_KEPT:
            _SPLINES.clear()
        rows = params.tolist()
        hit = _SPLINES[key] = (rows, row_max(rows[PERIOD]), columns(rows))
    return hit


def library_period_s(primitives) -> float:
    """The median gait period of a library's primitives: the runtime's one gait cycle (its clock when only
    poses play, the achieved measure's window, the report's settling), which a benchmark's holds are
    measured in too."""
    return float(np.median([float(np.max(p.params[PERIOD])) for p in primitives]))


def _period_s(p: Primitive) -> float:
    return float(p.params[PERIOD].max())  # ndarray.max: np.max's NaN, without its dispatch


def row_max(row: list[float]) -> float:
    """`_period_s` of a period row already converted to floats: ndarray.max's value, NaN if any is NaN."""
    m = max(row)
    if m == m and all(v == v for v in row):
        return m
    return math.nan


def primitive_source(p: Primitive, offset: np.ndarray | None = None) -> Source:
    """A library primitive's spline as a source, its offsets shifted by `offset` (a levelled stance)."""
    return Source(primitive=p, label=p.id, offset=None if offset is None else np.array(offset, dtype=np.float64))


def pose_source(pose: np.ndarray, label: str) -> Source:
    """A fixed pose as a source (rest, the measured pose at arming) to fade from or to."""
    return Source(pose=np.array(pose, dtype=np.float64), label=label)


class GaitGenerator:
    """Setpoints from the current source (a primitive's spline or a fixed pose) with cross-fades between
    sources: one gait phase shared by all, so a switch keeps the legs in step."""

    def __init__(self, start: Source, nominal_period_s: float = 1.0):
        self.phase = 0.0
        self.nominal_period_s = nominal_period_s
        self._from: list[tuple[float, Source]] = [(1.0, start)]
        self._to: Source = start
        self._alpha = 1.0  # fade progress 0 -> 1
        self._rate = 0.0  # alpha per second
        self._read: tuple | None = None  # the last output's phase, fade, sources and the periods it read

    # -- the mix -----------------------------------------------------------------------------------------
    def weights(self) -> list[tuple[float, Source]]:
        """The current mix as (weight, source) pairs summing to 1, the target last; a settled fade is the
        target alone."""
        a = self._alpha
        if a >= 1.0:
            return [(1.0, self._to)]
        mix = [(w * (1.0 - a), s) for w, s in self._from]
        mix.append((a, self._to))
        return mix

    @property
    def target(self) -> Source:
        """The source being faded to (the whole output once `fading` is False)."""
        return self._to

    @property
    def fading(self) -> bool:
        """Whether a cross-fade is still running: the state machine waits for it before a ramp counts as done."""
        return self._alpha < 1.0

    def fade_to(self, source: Source, window_s: float) -> None:
        """Cross-fade from whatever is output now to `source` over `window_s`."""
        mix = [(w, s) for w, s in self.weights() if w > 1e-3]
        mix.sort(key=lambda ws: -ws[0])
        mix = mix[:MAX_SOURCES]
        total = sum(w for w, _ in mix)
        self._from = [(w / total, s) for w, s in mix]
        self._to = source
        self._alpha = 0.0
        self._rate = 1.0 / window_s if window_s > 0 else float("inf")

    def reset_phase(self) -> None:
        """Restart the shared gait clock at phase 0 (the start of every source's cycle)."""
        self.phase = 0.0

    # -- one tick --------------------------------------------------------------------------------------
    def output(self) -> np.ndarray:
        """The mix at the current phase (`output_floats` as an array)."""
        return np.array(self.output_floats())

    def output_floats(self) -> list[float]:
        """The mix at the current phase as plain floats (the safety layer takes them as they are); summed in
        the mix's order, so a run is bit-identical (the same products and sums as numpy's on the sources'
        arrays). A settled mix is its target's values as read (their weight is 1.0, which changes no bit)."""
        phase = self.phase
        alpha = self._alpha
        if alpha >= 1.0:
            out, p = self._to.read(phase)
            periods = [p]
        else:
            mix = self.weights()
            (w0, s0), (w1, s1), *rest = mix  # a fade: its start mix (one source or more) and its target
            v0, p0 = s0.read(phase)
            v1, p1 = s1.read(phase)
            periods = [p0, p1]
            out = [w0 * a + w1 * b for a, b in zip(v0, v1, strict=True)]  # (w0 a) + (w1 b): the order of a sum
            for w, s in rest:
                v, p = s.read(phase)
                periods.append(p)
                out = [a + w * b for a, b in zip(out, v, strict=True)]
        # the periods this reading gave, for this tick's `advance` (the same values `period` reads)
        self._read = (phase, alpha, self._from, self._to, periods)
        return out

    def period(self) -> float:
        """The clock's period now: the weighted period of the gait sources (nominal if only poses). Right
        after `output`, at its phase and mix, the periods its reading of the parameters gave."""
        read = self._read
        cached = None
        # the mix is a function of the fade and its sources alone (`weights`)
        if read is not None and read[0] == self.phase and read[1] == self._alpha and read[2] is self._from \
                and read[3] is self._to:
            cached = read[4]
            if self._alpha >= 1.0 and cached[0] is not False:  # the target alone, at weight 1.0: the sum below
                p = cached[0]
                return self.nominal_period_s if p is None else (0.0 + 1.0 * p) / 1.0
        mix = self.weights()
        num = den = 0.0
        for k, (w, s) in enumerate(mix):
            p = cached[k] if cached is not None and cached[k] is not False else s.period
            if p is not None:
                num += w * p
                den += w
        return num / den if den > 0 else self.nominal_period_s

    def advance(self, dt: float) -> None:
        """Move the shared phase by `dt` seconds at the mix's weighted period and the fade by its rate; a
        period that makes the phase non-finite raises instead of sending NaN setpoints."""
        period = self.period()
        self._read = None
        phase = (self.phase + dt / period) % 1.0  # a zero period raises ZeroDivisionError here
        if not math.isfinite(phase):  # a subnormal period: NaN phase, every setpoint NaN from now on
            raise ArithmeticError(f"gait clock is not finite (period {period!r} s)")
        self.phase = phase
        if self._alpha < 1.0:
            self._alpha = min(1.0, self._alpha + dt * self._rate)
