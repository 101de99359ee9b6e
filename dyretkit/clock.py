"""Two clocks, each for what it is good at. The monotonic clock (`now_ns`) times the control loop, the
watchdogs and the jitter figures: a wall-clock step cannot make it run backwards. Logs and live topics are
stamped in wall-clock epoch time, as every ROS tool expects (REP 103's "time since the Unix epoch"), so a
dyretkit log lines up with any other bag: `EpochStamps` turns the caller's time into that, through one
offset fixed at the first stamp (docs/reference/logs.md, docs/decisions/0017)."""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from typing import Concatenate, ParamSpec, Protocol, TypeVar


def now_ns() -> int:
    """The one clock every timestamp uses (monotonic, integer ns): logs, watchdogs and the control loop
    agree, and a wall-clock step cannot make time run backwards."""
    return time.monotonic_ns()


def to_epoch_ns(t_ns: int, offset_ns: int) -> int:
    """A time on the caller's clock (monotonic, or a lockstep simulator's) as epoch nanoseconds: the one
    conversion, so a log's stamps and a live message's agree."""
    return int(t_ns) + offset_ns


class EpochStamps:
    """The conversion one log (or live stream) applies to every time it is handed. The offset is taken at
    the first call: epoch now minus that first time. On the monotonic clock that is the clocks' difference;
    on a lockstep simulator's clock it puts the simulated run at the wall-clock time it was recorded, so the
    intervals between messages stay exactly the caller's and what the run computes never depends on it."""

    def __init__(self) -> None:
        self.offset_ns: int | None = None
        self.on_first: Callable[[int, int], None] | None = None  # (offset_ns, first caller time): e.g. metadata
        self._first = threading.Lock()  # two threads' first stamps (a CAN receive thread, the loop) agree

    def __call__(self, t_ns: int) -> int:
        offset: int | None = self.offset_ns
        if offset is None:
            with self._first:
                fixed_here = self.offset_ns is None
                if self.offset_ns is None:
                    self.offset_ns = time.time_ns() - int(t_ns)
                offset = self.offset_ns
            assert offset is not None
            if fixed_here and self.on_first is not None:  # outside the lock: the hook may take the log's own
                self.on_first(offset, int(t_ns))
        return to_epoch_ns(t_ns, offset)


class _Stamped(Protocol):
    stamps: EpochStamps


S = TypeVar("S", bound=_Stamped)
P = ParamSpec("P")
R = TypeVar("R")


def stamped(method: Callable[Concatenate[S, int, P], R]) -> Callable[Concatenate[S, int, P], R]:
    """A channel method whose first argument is the caller's time: it receives the epoch stamp instead."""

    @functools.wraps(method)
    def wrapper(self: S, t_ns: int, *args: P.args, **kwargs: P.kwargs) -> R:
        return method(self, self.stamps(t_ns), *args, **kwargs)

    return wrapper


__all__ = ["EpochStamps", "now_ns", "stamped", "to_epoch_ns"]
