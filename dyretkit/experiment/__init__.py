"""`dyret experiment`: configurations x repetitions of `dyret evolve`, then the paper's metrics, statistics,
figures and table (docs/reproduction.md)."""

from typing import TYPE_CHECKING

from dyretkit.lazy import lazy_exports

if TYPE_CHECKING:
    from dyretkit.experiment.analysis import Analysis, RunData, analyse, load_run
    from dyretkit.experiment.design import Experiment, RunSpec, run_seed
    from dyretkit.experiment.metrics import map_metrics, reference_map
    from dyretkit.experiment.stats import holm, pairwise_ranksums

_EXPORTS = {
    "Analysis": "dyretkit.experiment.analysis",
    "RunData": "dyretkit.experiment.analysis",
    "analyse": "dyretkit.experiment.analysis",
    "load_run": "dyretkit.experiment.analysis",
    "Experiment": "dyretkit.experiment.design",
    "RunSpec": "dyretkit.experiment.design",
    "run_seed": "dyretkit.experiment.design",
    "map_metrics": "dyretkit.experiment.metrics",
    "reference_map": "dyretkit.experiment.metrics",
    "holm": "dyretkit.experiment.stats",
    "pairwise_ranksums": "dyretkit.experiment.stats",
}
__all__ = [
    "Analysis", "RunData", "analyse", "load_run", "Experiment", "RunSpec", "run_seed", "map_metrics",
    "reference_map", "holm", "pairwise_ranksums",
]
assert set(__all__) == set(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
