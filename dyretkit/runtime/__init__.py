"""The runtime: speed and turn-rate commands -> primitives -> safe setpoints on a bus (docs/runtime.md)."""

from typing import TYPE_CHECKING

from dyretkit.lazy import lazy_exports

if TYPE_CHECKING:
    from dyretkit.runtime.config import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime
    from dyretkit.runtime.safety import SafetyLayer
    from dyretkit.runtime.selection import Selector
    from dyretkit.runtime.state import State

_EXPORTS = {
    "Runtime": "dyretkit.runtime.runtime",
    "RuntimeConfig": "dyretkit.runtime.config",
    "SafetyLayer": "dyretkit.runtime.safety",
    "Selector": "dyretkit.runtime.selection",
    "State": "dyretkit.runtime.state",
}
__all__ = ["Runtime", "RuntimeConfig", "SafetyLayer", "Selector", "State"]
assert set(__all__) == set(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
