"""Logging: every stage hands messages to a recorder that writes MCAP (ROS 2 encoding) and Rerun; replay
turns any of our logs into a Rerun recording. See docs/logging.md."""

from typing import TYPE_CHECKING

from dyretkit.lazy import lazy_exports

if TYPE_CHECKING:
    from dyretkit.record.evolve_log import EvolveLogger
    from dyretkit.record.null import NullRecorder, RecorderLike
    from dyretkit.record.recorder import Recorder, base_metadata

_EXPORTS = {
    "EvolveLogger": "dyretkit.record.evolve_log",
    "NullRecorder": "dyretkit.record.null",
    "RecorderLike": "dyretkit.record.null",
    "Recorder": "dyretkit.record.recorder",
    "base_metadata": "dyretkit.record.recorder",
}
__all__ = ["EvolveLogger", "NullRecorder", "RecorderLike", "Recorder", "base_metadata"]
assert set(__all__) == set(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
