"""MAP-Elites with incremental upgrades (the paper's method) on pyribs."""

from typing import TYPE_CHECKING

from dyretkit.lazy import lazy_exports

if TYPE_CHECKING:
    from dyretkit.evolve.config import CONFIG_NAMES, EvolveConfig, load_config
    from dyretkit.evolve.metrics import archive_metrics, fitness_grid
    from dyretkit.evolve.run import RunResult, run_evolution

_EXPORTS = {
    "CONFIG_NAMES": "dyretkit.evolve.config",
    "EvolveConfig": "dyretkit.evolve.config",
    "load_config": "dyretkit.evolve.config",
    "archive_metrics": "dyretkit.evolve.metrics",
    "fitness_grid": "dyretkit.evolve.metrics",
    "RunResult": "dyretkit.evolve.run",
    "run_evolution": "dyretkit.evolve.run",
}
__all__ = [
    "CONFIG_NAMES", "EvolveConfig", "load_config", "archive_metrics", "fitness_grid", "RunResult",
    "run_evolution",
]
assert set(__all__) == set(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
