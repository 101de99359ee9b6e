"""What crosses into the control loop from outside it: command values, the recorder, callbacks, and the
library's numbers. The loop is a safety boundary (docs/runtime.md, "Faults and failures"): nothing handed
in from outside may raise through it and leave an armed robot without a ramp to rest and a disarm. Each
crossing is checked or wrapped here, once, so the runtime itself only has to handle its own errors.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from typing import Any

import numpy as np

from dyretkit.errors import UserError
from dyretkit.gait.spline import PERIOD
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.record.null import RECORDER_METHODS, NullRecorder, RecorderLike
from dyretkit.userdata import printable

# A gait period the runtime can run: at least two control ticks per cycle (fewer aliases it into a
# different motion), at most a minute (the achieved-velocity window is one period of samples; beyond a
# minute a "gait" is a pose). The library validator may be stricter; this is what the runtime itself needs.
MIN_TICKS_PER_PERIOD = 2
MAX_PERIOD_S = 60.0

__all__ = ["RECORDER_METHODS", "GuardedProgress", "GuardedRecorder", "check_library", "command_value",
           "describe"]


def command_value(v: Any, name: str) -> float:
    """`v` as a command component. A bool (an int in Python: True would be 1 m/s), a string, or an
    integer beyond the double range is a caller's bug, refused with TypeError/ValueError; NaN and inf
    are returned as they are (the runtime rejects them without raising: a controller's arithmetic can
    produce them, and the dead-man timeout then stops the robot)."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real):
        raise TypeError(f"command {name} must be a real number (m/s or rad/s), got {type(v).__name__} "
                        f"{printable(repr(v), 40) if not isinstance(v, int) else v}")
    try:
        return float(v)
    except OverflowError:
        bits = int(math.trunc(v)).bit_length()  # trunc: typeshed's Real has no __int__, only __trunc__
        raise ValueError(f"command {name} is an integer of {bits} bits, beyond the double range") from None


def check_library(library: PrimitiveLibrary, period_s: float) -> None:
    """Refuse, before anything is armed, a library whose numbers the runtime cannot run (a period of
    5e-324 s divides the gait clock by zero; 1e300 s overflows the measurement window)."""
    lo = MIN_TICKS_PER_PERIOD * period_s
    if not library.primitives:
        raise UserError(f"library {printable(library.name, 60)}: holds no primitive")
    if lo > MAX_PERIOD_S:  # no period fits at all: the rate is the problem, not the library
        raise UserError(f"a control tick of {period_s:g} s is too slow for any gait: a gait period needs "
                        f"{MIN_TICKS_PER_PERIOD} ticks, so at least {lo:g} s, beyond the {MAX_PERIOD_S:g} s limit")
    for p in library.primitives:
        where = f"library {printable(library.name, 60)}, primitive {printable(str(p.id), 60)}"
        params = np.asarray(p.params, dtype=np.float64)
        if params.shape != (5, 12) or not np.all(np.isfinite(params)):
            raise UserError(f"{where}: parameters must be a finite 5 x 12 array")
        per = params[PERIOD]
        bad = np.flatnonzero(~((per >= lo) & (per <= MAX_PERIOD_S)))
        if bad.size:
            raise UserError(f"{where}: period {float(per[bad[0]])!r} s outside what the runtime can run "
                            f"([{lo:g}, {MAX_PERIOD_S:g}] s at this control rate)")


def describe(exc: BaseException, limit: int = 160) -> str:
    """An exception as one printable line for a fault reason or an event."""
    return printable(f"{type(exc).__name__}: {exc}", limit)


class GuardedRecorder(NullRecorder):
    """The runtime's view of a recorder: the first exception from it (a full disk, a size limit, a bug)
    stops logging, never the loop. The failed recorder is never called again, `close()` and `stop()`
    included; `on_failure(method, reason)` is told once. Typed as `NullRecorder` (the Protocol's
    signatures; its `close` does nothing: the recorder's owner closes it); each instance binds every
    method of `RECORDER_METHODS` to the guarded call, or to a no-op where the recorder lacks it."""

    def __init__(self, inner: RecorderLike | Any, on_failure: Callable[[str, str], None]):
        self.inner = inner
        self.error: str | None = None
        self.failed_in: str | None = None
        self._on_failure = on_failure
        for name in RECORDER_METHODS:
            target = getattr(inner, name, None)
            setattr(self, name, self._wrap(name, target) if target is not None else _nothing)

    def _wrap(self, name: str, method: Callable[..., object]) -> Callable[..., None]:
        inner: Any = self.inner
        # a recorder that latches its failure (`record.Recorder.failed`) may have failed under another caller
        # (the sensors' log, `bus.sensing.SensedBus`): it then ignores this call without raising, and the run
        # must still learn that its log stopped
        latches = isinstance(getattr(inner, "failed", 0), str | type(None))

        def call(*args: Any, **kwargs: Any) -> None:
            if self.error is not None:
                return
            try:
                method(*args, **kwargs)
            except Exception as exc:
                self.error, self.failed_in = describe(exc), name
                self._on_failure(name, self.error)
                return
            if latches and inner.failed is not None:
                self.error, self.failed_in = printable(str(inner.failed), 160), name
                self._on_failure(name, self.error)

        return call

    @property
    def ok(self) -> bool:
        """False once the recorder has failed: the log then ends at that record, and the report says so."""
        return self.error is None


def _nothing(*args: Any, **kwargs: Any) -> None:
    return None


class GuardedProgress:
    """A progress bar that breaks (a closed terminal) goes quiet instead of stopping the loop."""

    def __init__(self, inner):
        self.inner = inner

    def update(self, n: int = 1) -> None:
        """Pass `n` ticks on; the first exception silences the bar for good rather than reaching the loop."""
        if self.inner is None:
            return
        try:
            self.inner.update(n)
        except Exception:
            self.inner = None
