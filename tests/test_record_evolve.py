"""EvolveLogger: evolve.mcap holds every generation's metrics and archive; the .rrd the heatmaps and curves."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rrd_support import rrd_rows

from dyretkit.errors import UserError
from dyretkit.record import EvolveLogger
from dyretkit.record.evolve_log import heatmap_rgba

EXTENT = (-0.5, 0.5, 0.0, 0.3)


def grids(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    g = np.full((5, 7), np.nan)
    for _ in range(n):
        cells = rng.integers(0, g.size, 6)
        g.flat[cells] = rng.random(6)
        out.append(g.copy())
    return out


def test_evolve_log_round_trips_archive_and_metrics(tmp_path):
    gs = grids(3)
    with EvolveLogger(tmp_path, rrd=tmp_path / "evolve.rrd", metadata={"config": "quick"}) as log:
        for i, g in enumerate(gs):
            log.generation(i, evals=(i + 1) * 40, stage="simple", metrics={"coverage": np.mean(~np.isnan(g)),
                                                                           "qd_score": float(np.nansum(g))},
                           fitness_grid=g, extent=EXTENT)
    with open(tmp_path / "evolve.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        archives, docs = [], []
        for _, channel, _, msg in reader.iter_decoded_messages():
            if channel.topic == "/evolve/archive":
                dims = [(d.label, d.size) for d in msg.layout.dim]
                archives.append(np.array(msg.data, dtype=np.float64).reshape([s for _, s in dims]))
            else:
                docs.append(json.loads(msg.data))
        assert {m.name: m.metadata for m in reader.iter_metadata()}["dyret_evolve"] == {"config": "quick"}
    assert dims == [("turn_rate", 5), ("speed", 7)]
    for got, want in zip(archives, gs, strict=True):
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))  # empty cells stay empty
        np.testing.assert_allclose(got[~np.isnan(got)], want[~np.isnan(want)], rtol=1e-6)
    assert [d["gen"] for d in docs] == [0, 1, 2] and docs[2]["evals"] == 120
    assert docs[1]["extent"] == list(EXTENT) and docs[1]["metrics"]["qd_score"] == pytest.approx(np.nansum(gs[1]))
    rows = rrd_rows(tmp_path / "evolve.rrd")[0]
    assert rows["/archive/heatmap"] == 3 and rows["/archive/fitness"] == 3
    assert rows["/metrics/coverage"] == 3 and rows["/metrics/qd_score"] == 3


def test_heatmap_orients_turn_rate_upwards_and_hides_empty_cells():
    g = np.full((3, 2), np.nan)
    g[2, 1] = 1.0  # highest turn rate, highest speed
    img = heatmap_rgba(g)
    assert img.shape == (3, 2, 4) and img[0, 1, 3] == 255  # top-right, opaque
    assert (img[1:, :, 3] == 0).all() and img[0, 0, 3] == 0


def test_evolve_log_rejects_a_flat_grid(tmp_path):
    with EvolveLogger(tmp_path, metadata={}) as log, pytest.raises(UserError, match="2-D"):
        log.generation(0, 1, "simple", {}, np.zeros(4), EXTENT)


def test_a_resumed_run_adds_a_log_segment_and_keeps_the_first(tmp_path):
    g = grids(1)[0]
    for gen in (0, 1):  # two processes on one run directory, as after a kill and --resume
        with EvolveLogger(tmp_path, metadata={}) as log:
            log.generation(gen, 10, "simple", {}, g, EXTENT)
    gens = []
    for name in ("evolve.mcap", "evolve.1.mcap"):
        with open(tmp_path / name, "rb") as fh:
            gens += [json.loads(m.data)["gen"]
                     for _, _, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                         topics=["/evolve/generation"])]
    assert gens == [0, 1]
