"""Run directories for the library tests, made the way `dyret evolve` makes them (docs/evolve.md contract):
real evaluations of real genomes, binned into a grid, saved with `save_archive`, plus config.yaml and
run.json. Short 2 s evaluations keep the tests fast; the library format does not care."""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml
from worker_cache import shared_evaluation

from dyretkit import __version__
from dyretkit.evaluate import EvalConfig
from dyretkit.evolve.rundir import ArchiveSnapshot, save_archive
from dyretkit.gait import builtin_layout, upgrade_genes
from dyretkit.library import format as fmt
from dyretkit.library.writer import seal_line
from dyretkit.robot import load_meta, model_hash

DIMS = [20, 20]
RANGES = {"turn_rate": [-1.0, 1.0], "speed": [-0.3, 0.3]}
# a strict tilt limit: on the servo model (docs/model.md) random gaits rarely fall within 2 s at the real
# 0.785 rad, and the export tests need fallen elites to exclude
EVAL = EvalConfig(duration_s=2.0, tilt_limit_rad=0.2)
# a two-condition certification suite the export tests share: strong enough that some gaits leave their cell
TINY_SUITE = """\
name: tiny
conditions:
  - name: slippery
    variation: {friction: 0.5}
  - name: soft
    variation: {servo_kp: 0.6}
"""


@lru_cache(maxsize=4)
def _evaluated(seed: int, n_simple: int, n_complex: int):
    """Genomes in the final (complex) layout, their layout of origin, and their evaluation."""
    rng = np.random.default_rng(seed)
    simple, complex_ = builtin_layout("simple"), builtin_layout("complex")
    g_simple = rng.random((n_simple, simple.size))
    g_complex = rng.random((n_complex, complex_.size))
    genes = np.concatenate([upgrade_genes(simple, complex_, g_simple), g_complex])
    layout = np.array(["simple"] * n_simple + ["complex"] * n_complex)
    params = complex_.params(genes)
    return genes, params, layout, shared_evaluation(params, EVAL, 1)  # once per test run (worker_cache)


def cells_of(turn_rate: np.ndarray, speed: np.ndarray) -> np.ndarray:
    nx, ny = DIMS
    (xlo, xhi), (ylo, yhi) = RANGES["turn_rate"], RANGES["speed"]
    ix = np.clip(np.floor((turn_rate - xlo) / (xhi - xlo) * nx), 0, nx - 1).astype(np.int64)
    iy = np.clip(np.floor((speed - ylo) / (yhi - ylo) * ny), 0, ny - 1).astype(np.int64)
    return ix * ny + iy


def make_run_dir(path: Path, seed: int = 0, n_simple: int = 16, n_complex: int = 32, complete: bool = True,
                 model_sha: str | None = None, earlier: bool = False) -> Path:
    genes, params, layout, res = _evaluated(seed, n_simple, n_complex)
    cells = cells_of(res.turn_rate, res.speed)
    best: dict[int, int] = {}
    for i, c in enumerate(cells):  # one elite per cell: the fittest
        if c not in best or res.fitness[i] > res.fitness[best[c]]:
            best[int(c)] = i
    keep = np.array(sorted(best.values()))
    snap = ArchiveSnapshot(index=cells[keep], genes=genes[keep], params=params[keep], fitness=res.fitness[keep],
                           normalized_fitness=res.normalized_fitness[keep], time_upright=res.time_upright[keep],
                           fallen=res.fallen[keep], turn_rate=res.turn_rate[keep], speed=res.speed[keep],
                           layout=layout[keep])
    path.mkdir(parents=True, exist_ok=True)
    save_archive(path / "archive.npz", snap)
    if earlier:
        # a snapshot as `dyret evolve` leaves one: each cell's runner-up (the elite it held before), and the
        # final elites again, which a reader must not offer twice
        second: dict[int, int] = {}
        for i, c in enumerate(cells):
            if i != best[int(c)] and (c not in second or res.fitness[i] > res.fitness[second[c]]):
                second[int(c)] = i
        rows = np.array(sorted(second.values()) + keep.tolist())
        save_archive(path / "snapshots" / "gen_00001.npz", ArchiveSnapshot(
            # an earlier stage's genes: fewer of them (the snapshot of a Simple stage holds 3 per elite)
            index=cells[rows], genes=genes[rows][:, :3], params=params[rows], fitness=res.fitness[rows],
            normalized_fitness=res.normalized_fitness[rows], time_upright=res.time_upright[rows],
            fallen=res.fallen[rows], turn_rate=res.turn_rate[rows], speed=res.speed[rows], layout=layout[rows]))
    meta = load_meta()
    config = {"name": "library-test", "seed": seed, "eval": EVAL.to_dict(),
              "stages": [{"layout": "simple", "until": 0.3}, {"layout": "complex", "until": 1.0}]}
    (path / "config.yaml").write_text(yaml.safe_dump(config))
    run = {
        "toolkit_version": __version__, "config_name": "library-test", "seed": seed, "evals": len(genes),
        "init": 0, "evaluations_done": len(genes), "generation": 1, "complete": complete,
        "command_line": ["dyret", "evolve", "--config", "library-test", "--out", str(path)],
        "git_commit": None, "stages": config["stages"], "final_layout": "complex",
        "layouts": {name: builtin_layout(name).describe() for name in ("simple", "complex")},
        "grid": {"dims": DIMS, "ranges": RANGES}, "eval": EVAL.to_dict(),
        "model": {"name": meta.name, "sha256": model_sha or model_hash(), "femur_mm": 0.0, "tibia_mm": 0.0},
    }
    (path / "run.json").write_text(json.dumps(run, indent=2))
    return path


def reseal(libdir: Path) -> None:
    """Recompute every checksum after a deliberate edit, so a test reaches the check behind them."""
    manifest_path = libdir / fmt.MANIFEST
    try:
        doc = json.loads(manifest_path.read_bytes())
    except ValueError:
        doc = None
    if isinstance(doc, dict) and isinstance(doc.get("files"), dict):
        changed = False
        for name in list(doc["files"]):
            f = libdir / name
            if f.is_file() and isinstance(doc["files"][name], dict):
                data = f.read_bytes()
                entry = {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}
                if {k: doc["files"][name].get(k) for k in entry} != entry:
                    doc["files"][name].update(entry)
                    changed = True
        if changed:  # otherwise keep the manifest's bytes exactly as the test wrote them
            manifest_path.write_text(json.dumps(doc, indent=2) + "\n")
    (libdir / fmt.MANIFEST_SHA).write_bytes(seal_line(manifest_path.read_bytes()))


def edit_manifest(libdir: Path, fn) -> None:
    doc = json.loads((libdir / fmt.MANIFEST).read_bytes())
    fn(doc)
    (libdir / fmt.MANIFEST).write_text(json.dumps(doc, indent=2) + "\n")
    reseal(libdir)


def export_lab(run_dir: Path, root: Path, version: str = "1.0.0") -> Path:
    """`run_dir` exported through the CLI, as a user would, to root/lab/VERSION (the fixtures' library)."""
    from dyretkit.cli import main

    assert main(["export", str(run_dir), "--name", "lab", "--version", version, "--out", str(root)]) == 0
    return root / "lab" / version


def copy_lab(lib: Path, tmp_path: Path) -> Path:
    """A private copy of an exported library (tmp_path/lab/VERSION) for a test to change."""
    import shutil

    d = tmp_path / "lab" / lib.name
    shutil.copytree(lib, d)
    return d


def unreadable_run(tmp_path: Path) -> Path:
    """A run directory whose archive is not an archive: an export that reads it fails, so a test that sees
    a suite's refusal instead knows the suite was checked before the run was read."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    (run / "config.yaml").write_text("name: x\n")
    (run / "archive.npz").write_bytes(b"not an archive")
    return run
