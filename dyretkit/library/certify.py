"""Export-time certification: labels a robot can rely on, measured on scenarios evolution never saw.

Evolution labels a gait from a few scenarios drawn from its own genome and the run's seed, and MAP-Elites
then keeps, per cell, the gait those few scenarios favoured: the labels are optimistic, selected on the
same draws they were measured on. A certification profile (data: `sim/certify/*.yaml`) re-evaluates every
candidate under its own, held-out scenarios (another `scenario_seed`) with ranges at least as wide as the
differences a real DyRET meets, every scenario of them varied. The label becomes the median over those
scenarios (the centre of what the gait does across them, so a condition at either end of a range is half
the range away, not all of it), and the stored spread and fall rate are theirs. The library records the
profile's evaluation settings as its own, so `dyret library validate --resimulate` reproduces every
label and spread exactly (docs/robustness.md, "Certification").
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.evaluate.config import EvalConfig
from dyretkit.evaluate.result import EvalResult
from dyretkit.library import format as fmt
from dyretkit.resources import resource_dir
from dyretkit.schema import Custom, Field, Record, Text, Where
from dyretkit.userdata import read_yaml

BATCH = 16  # genomes per evaluator call: a progress step, and the unit a worker's slice is cut from


def profiles_dir() -> Path:
    return resource_dir("sim") / "certify"


def profile_names() -> list[str]:
    return sorted(p.stem for p in profiles_dir().glob("*.yaml"))


@dataclass(frozen=True)
class Profile:
    """A certification profile: its name (recorded in the manifest) and the `eval` overrides it applies
    on top of the run's own evaluation settings."""

    name: str
    description: str
    overrides: dict
    path: Path


def profile_path(text: str) -> Path:
    """`--certify`: a name of sim/certify/ (`default`) or a YAML file."""
    p = Path(text)
    if p.suffix in (".yaml", ".yml") or os.sep in text or p.exists():
        if not p.is_file():
            raise UserError(f"--certify {text}: certification profile not found")
        return p
    if not fmt.NAME_RE.match(text) or not (profiles_dir() / f"{text}.yaml").is_file():
        raise UserError(f"--certify {text}: unknown certification profile (known: "
                        f"{', '.join(profile_names()) or 'none'}; or give a .yaml file)")
    return profiles_dir() / f"{text}.yaml"


def load_profile(text: str) -> Profile:
    """A profile file, checked whole before any gait is simulated (keys and values, one line each)."""
    path = profile_path(text)
    doc = read_yaml(path, "certification profile")
    root = Where(str(path))
    if not isinstance(doc, dict):
        root.fail("expected a mapping with 'eval'")
    p = PROFILE({"name": path.stem, **doc}, root)
    profile = Profile(name=p["name"], description=p["description"], overrides=p["eval"], path=path)
    if certification_config(EvalConfig(), profile).scenarios < 2:
        root.key("eval").key("scenarios").fail("certification needs at least 2 scenarios")
    return profile


def _overrides(v: object, where: Where) -> dict:
    """A profile's `eval:`: EvalConfig keys, each known and in range on its own (the run's fill the rest)."""
    if not isinstance(v, dict) or not v:
        where.fail("expected a mapping of evaluation settings (docs/robustness.md)")
    EvalConfig.from_dict(v, where=where)
    return dict(v)


# A certification profile file (dyretkit.schema)
PROFILE = Record({"name": Field(fmt.NAME), "description": Field(Text(), ""),
                  "eval": Field(Custom(_overrides, "a mapping of evaluation settings"),
                                help="the evaluation settings it certifies with")})


def certification_config(run_cfg: EvalConfig, profile: Profile) -> EvalConfig:
    """The run's evaluation settings (duration, sampling, fall tests, leg lengths) with the profile's
    scenarios and ranges: the gait is judged as it was evolved, on other and wider draws."""
    return EvalConfig.from_dict({**run_cfg.to_dict(), **profile.overrides}, where=f"{profile.path}: eval")


def certify(params: np.ndarray, cfg: EvalConfig, workers: int | None = None) -> EvalResult:
    """Robust labels of the candidates (n, 5, 12) under `cfg`, with a progress bar. A genome's result does
    not depend on its batch or worker, so the library is the same on any number of cores."""
    from tqdm import tqdm

    from dyretkit.evaluate import Evaluator

    params = np.asarray(params, dtype=np.float64).reshape(-1, 5, 12)
    batches = [np.arange(i, min(i + BATCH, len(params))) for i in range(0, len(params), BATCH)]
    parts: list[EvalResult] = []
    with Evaluator(cfg, workers=workers or os.cpu_count() or 1) as ev, \
            tqdm(total=len(params), desc=f"certifying ({cfg.scenarios} scenarios each)", unit="gait",
                 disable=None) as bar:
        for b in batches:
            parts.append(ev.evaluate(params[b]))
            bar.update(len(b))
    return parts[0] if len(parts) == 1 else EvalResult.concat(parts)


def cells_of(turn: np.ndarray, speed: np.ndarray, dims: list[int],
             ranges: dict[str, tuple[float, float]]) -> np.ndarray:
    """Row-major grid cells of descriptor values, clipped to the grid as the archive clips them."""
    (tlo, thi), (slo, shi) = ranges[fmt.DESCRIPTORS[0][0]], ranges[fmt.DESCRIPTORS[1][0]]
    it = np.clip(np.floor((np.asarray(turn) - tlo) / (thi - tlo) * dims[0]), 0, dims[0] - 1).astype(np.int64)
    js = np.clip(np.floor((np.asarray(speed) - slo) / (shi - slo) * dims[1]), 0, dims[1] - 1).astype(np.int64)
    return it * dims[1] + js


def one_per_cell(cells: np.ndarray, fitness: np.ndarray) -> np.ndarray:
    """Indices to keep so each cell holds one gait: the fittest (ties: the first), as the archive would."""
    order = np.lexsort((np.arange(len(cells)), -np.asarray(fitness)))
    _, first = np.unique(cells[order], return_index=True)
    return np.sort(order[first])
