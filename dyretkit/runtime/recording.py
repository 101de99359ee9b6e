"""The recorder the runtime talks to. Both names are defined once, in `dyretkit.record`; `NullRecorder`
comes from the light `record.null` so importing the runtime costs no MuJoCo viewer, mcap or Rerun, and
`Recorder` is imported the first time it is named (a run that logs).

`Fanout` is how one record reaches both the run's log and the report's accounting
(`runtime.report.ReportSink`): the runtime makes each call once, and the two cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dyretkit.lazy import lazy_exports
from dyretkit.record.null import RECORDER_METHODS, NullRecorder, RecorderLike

if TYPE_CHECKING:
    from dyretkit.record.recorder import Recorder

__getattr__, _ = lazy_exports(__name__, {"Recorder": "dyretkit.record.recorder"})

__all__ = ["Fanout", "NullRecorder", "Recorder", "RecorderLike"]


class Fanout(NullRecorder):
    """Every recorder call to each of `recorders`, in order. Typed as `NullRecorder` (the Protocol's
    signatures; `close` is not passed on: each recorder's owner closes it); each instance binds the methods
    of `RECORDER_METHODS` once, so a call costs one loop over the bound methods."""

    def __init__(self, *recorders: RecorderLike):
        self.recorders = recorders
        for name in RECORDER_METHODS:
            setattr(self, name, _fan([getattr(r, name) for r in recorders]))


def _fan(methods: list[Callable[..., object]]) -> Callable[..., Any]:
    if len(methods) == 1:  # one recorder: its own method, without a loop around it (a tick makes several calls)
        return methods[0]

    def call(*args: Any, **kwargs: Any) -> None:
        for method in methods:
            method(*args, **kwargs)

    return call
