"""Fitness and descriptors of gaits in MuJoCo (the paper's eq. 1-4), batched and parallel."""

from typing import TYPE_CHECKING

from dyretkit.lazy import lazy_exports

if TYPE_CHECKING:
    from dyretkit.evaluate.config import EvalConfig
    from dyretkit.evaluate.evaluator import evaluate_params
    from dyretkit.evaluate.result import EvalResult
    from dyretkit.evaluate.robust import evaluate_genomes, evaluate_robust
    from dyretkit.evaluate.workers import Evaluator

_EXPORTS = {
    "EvalConfig": "dyretkit.evaluate.config",
    "EvalResult": "dyretkit.evaluate.result",
    "Evaluator": "dyretkit.evaluate.workers",
    "evaluate_params": "dyretkit.evaluate.evaluator",
    "evaluate_genomes": "dyretkit.evaluate.robust",
    "evaluate_robust": "dyretkit.evaluate.robust",
}
__all__ = ["EvalConfig", "EvalResult", "Evaluator", "evaluate_params", "evaluate_genomes", "evaluate_robust"]
assert set(__all__) == set(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
