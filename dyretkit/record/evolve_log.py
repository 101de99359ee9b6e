"""The log of a `dyret evolve` run: evolve.mcap (per generation: metrics and the whole archive) and an .rrd
(the archive heatmap per generation and the metric curves).

A generation takes seconds, so every generation is flushed to disk at once: a killed evolve run keeps its
log up to the last finished generation, like its checkpoints.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colormaps

from dyretkit.clock import EpochStamps, now_ns
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path
from dyretkit.record.mcap_log import McapLog, to_json
from dyretkit.record.schemas import EVOLVE_TOPICS

if TYPE_CHECKING:  # the Rerun SDK (~1 s of CPU to import) only for a run that writes an .rrd
    import rerun as rr
    import rerun.blueprint as rrb

EVOLVE_LOG = "evolve.mcap"
EVOLVE_METADATA = "dyret_evolve"


def heatmap_rgba(grid: np.ndarray) -> np.ndarray:
    """(n_turn, n_speed) in [0, 1], NaN empty -> RGBA image, highest turn rate in the top row; empty cells
    transparent so an unfilled archive reads as one."""
    img = colormaps["viridis"](np.nan_to_num(np.clip(grid, 0.0, 1.0), nan=0.0))
    img[np.isnan(grid)] = (0.0, 0.0, 0.0, 0.0)
    return (img[::-1] * 255).round().astype(np.uint8)


def log_segment(run_dir: Path) -> Path:
    """evolve.mcap, or for a resumed run the next evolve.<k>.mcap: the log of the generations before the
    interruption is kept, never overwritten (each segment holds the generations run in one process)."""
    path = run_dir / EVOLVE_LOG
    k = 0
    while path.exists():
        k += 1
        path = run_dir / f"evolve.{k}.mcap"
    return path


def evolve_blueprint() -> rrb.Blueprint:
    """The Rerun layout of an evolve log: the archive heatmap beside the metric curves, so the viewer opens on
    what a run is judged by."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial2DView(origin="archive/heatmap", name="archive (rows: turn rate high→low, cols: speed)"),
        rrb.TimeSeriesView(origin="metrics", name="metrics"),
    ), collapse_panels=False)


def log_generation(rec: rr.RecordingStream, gen: int, evals: int, stage: str, metrics: dict[str, float]) -> None:
    """One generation's stage and metric curves; also sets the time of the archive logged after it. Shared by
    the live `.rrd` and `dyret replay` of evolve.mcap, so both are the same recording."""
    import rerun as rr

    rec.set_time("generation", sequence=int(gen))
    rec.set_time("evals", sequence=int(evals))
    rec.log("archive/stage", rr.TextLog(f"generation {gen}: stage {stage}"))
    for name, value in metrics.items():
        rec.log(f"metrics/{name}", rr.Scalars(float(value)))


def log_archive(rec: rr.RecordingStream, grid: np.ndarray) -> None:
    """The archive grid as a picture (`heatmap_rgba`, the colours of the PNG heatmaps) and as a tensor of the
    values, for the viewer's hover."""
    import rerun as rr

    rec.log("archive/heatmap", rr.Image(heatmap_rgba(grid)))
    rec.log("archive/fitness", rr.Tensor(grid, dim_names=["turn_rate", "speed"], value_range=(0, 1)))


class EvolveLogger:
    """The evolve run's log (MCAP, and Rerun if asked): per-generation metrics and archive pictures, handed in
    by the evolver, which knows nothing of the file formats."""

    def __init__(self, run_dir: Path, *, rrd: Path | None = None, metadata: dict[str, str]):
        self.run_dir = Path(run_dir)
        self._stack = contextlib.ExitStack()
        self.mcap = McapLog(log_segment(self.run_dir), EVOLVE_TOPICS, metadata=metadata,
                            metadata_name=EVOLVE_METADATA)
        self._stack.callback(self.mcap.close)
        self.stamps = EpochStamps()  # log times in epoch ns, as a run log's (docs/reference/logs.md)
        self.rec: rr.RecordingStream | None = None
        if rrd is not None:
            from dyretkit.record.rerun_log import open_stream

            tmp = self._stack.enter_context(atomic_path(rrd, follow_links=True))
            self.rec = open_stream(rrd=tmp, connect=None, spawn=False, joints=(), application_id="dyret_evolve",
                                   bp=evolve_blueprint())
            self._stack.callback(self._close_rerun)
        self.closed = False

    def __enter__(self) -> EvolveLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def generation(self, gen: int, evals: int, stage: str, metrics: dict[str, float], fitness_grid: np.ndarray,
                   extent: tuple[float, float, float, float]) -> None:
        """Log one generation: its metrics and the archive's fitness grid (turn rate x speed), checked to be
        2-D, so a run can be watched and replayed generation by generation."""
        grid = np.asarray(fitness_grid, dtype=np.float64)
        if grid.ndim != 2:
            raise UserError(f"archive grid must be 2-D (turn, speed), got shape {grid.shape}")
        t = self.stamps(now_ns())
        doc = {"gen": int(gen), "evals": int(evals), "stage": stage,
               "metrics": {k: float(v) for k, v in metrics.items()}, "extent": [float(x) for x in extent]}
        self.mcap.write("/evolve/generation", to_json(doc), t)
        n_turn, n_speed = grid.shape
        self.mcap.write("/evolve/archive", {
            "layout": {"dim": [{"label": "turn_rate", "size": n_turn, "stride": n_turn * n_speed},
                               {"label": "speed", "size": n_speed, "stride": n_speed}], "data_offset": 0},
            "data": grid.astype(np.float32).ravel().tolist()}, t)
        self.mcap.flush()
        if self.rec is not None:
            log_generation(self.rec, gen, evals, stage, metrics)
            log_archive(self.rec, grid)

    def _close_rerun(self) -> None:
        assert self.rec is not None
        self.rec.flush()
        self.rec.disconnect()

    def close(self) -> None:
        """Finish the MCAP and the Rerun stream (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._stack.close()
