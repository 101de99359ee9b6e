"""CI runs the suite on two workers (`pytest -n 2`, docs/testing.md "Running in parallel"): a skip is still a
failure there, a module fixture is still computed once, and `realtime` tests never run at the same time as
each other. Each check runs a small suite of its own under the real conftest in a fresh pytest process."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from test_ci_skips import ROOT, _pytest

INI = """\
[pytest]
addopts = --dist loadgroup
markers =
    realtime: wall-clock scheduling
"""

SUITE = '''\
import json, os, time
from pathlib import Path

import pytest

OUT = Path(__file__).parent / "seen"


def _note(kind):
    OUT.mkdir(exist_ok=True)
    t0 = time.monotonic()
    time.sleep(0.2)  # long enough that two tests run at once would overlap
    rec = {"kind": kind, "worker": os.environ.get("PYTEST_XDIST_WORKER"), "t0": t0, "t1": time.monotonic()}
    (OUT / f"{kind}-{time.monotonic_ns()}-{os.getpid()}.json").write_text(json.dumps(rec))


@pytest.fixture(scope="module")
def costly():
    _note("fixture")
    return 1


@pytest.mark.parametrize("i", range(6))
def test_shares_the_fixture(costly, i):
    assert costly == 1


@pytest.mark.realtime
@pytest.mark.parametrize("i", range(4))
def test_on_the_wall_clock(i):
    _note("realtime")


@pytest.mark.parametrize("i", range(8))
def test_plain(i):
    _note("plain")
'''


def _suite(tmp_path: Path) -> Path:
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text(INI)
    (tmp_path / "test_p.py").write_text(SUITE)
    return tmp_path


def test_two_workers_compute_a_module_fixture_once_and_run_realtime_tests_one_at_a_time(tmp_path):
    res = _pytest([str(_suite(tmp_path)), "-n", "2"], tmp_path)
    assert res.returncode == 0 and "18 passed" in res.stdout, res.stdout + res.stderr
    seen = [json.loads(p.read_text()) for p in (tmp_path / "seen").iterdir()]
    assert {r["worker"] for r in seen if r["kind"] == "plain"} == {"gw0", "gw1"}  # the run was parallel
    assert sum(r["kind"] == "fixture" for r in seen) == 1
    rt = sorted((r for r in seen if r["kind"] == "realtime"), key=lambda r: r["t0"])
    assert len(rt) == 4 and len({r["worker"] for r in rt}) == 1
    assert all(a["t1"] <= b["t0"] for a, b in zip(rt, rt[1:], strict=False))  # never two at once


def test_a_skip_is_a_failure_on_two_workers_too(tmp_path):
    shutil.copy(ROOT / "tests" / "conftest.py", tmp_path / "conftest.py")
    (tmp_path / "pytest.ini").write_text(INI)
    (tmp_path / "test_s.py").write_text(
        "import pytest\n\n@pytest.mark.realtime\ndef test_needs_a_tool():\n    pytest.skip('tool X not installed')\n\n"
        "def test_fine():\n    pass\n")
    ci = _pytest([str(tmp_path), "-n", "2"], tmp_path, CI="true")
    assert ci.returncode == 1, ci.stdout
    assert "1 failed, 1 passed" in ci.stdout
    assert "skipped in CI" in ci.stdout and "tool X not installed" in ci.stdout


def test_an_evaluation_shared_by_the_workers_is_made_once_and_read_back_bit_for_bit(tmp_path, monkeypatch):
    """tests/worker_cache.py: the first worker evaluates and stores; the next reads what was stored (a
    stored label changed by hand comes back changed: it was read, not recomputed), the same bits as a fresh
    evaluation; other settings are another file."""
    from dataclasses import fields

    import numpy as np
    from conftest import SHARED_DIR_ENV
    from worker_cache import shared_evaluation

    from dyretkit.evaluate.config import EvalConfig
    from dyretkit.lab.sampled import evaluate_here

    params = np.random.default_rng(3).uniform(0.2, 0.8, (2, 5, 12))
    params[:, 4] = 1.0  # a 1 s period
    cfg = EvalConfig(duration_s=0.5)
    fresh = evaluate_here(params, cfg, 1)
    monkeypatch.setenv(SHARED_DIR_ENV, str(tmp_path))
    made = shared_evaluation(params, cfg, 1)
    (stored,) = tmp_path.glob("evaluation-*.npz")
    for got in (made, shared_evaluation(params, cfg, 1)):
        for f in fields(got):
            np.testing.assert_array_equal(getattr(got, f.name), getattr(fresh, f.name), err_msg=f.name)
    with np.load(stored) as z:
        doc = {k: z[k] for k in z.files}
    doc["speed"] = doc["speed"] + 1.0
    np.savez(stored, **doc)
    np.testing.assert_array_equal(shared_evaluation(params, cfg, 1).speed, fresh.speed + 1.0)
    shared_evaluation(params, EvalConfig(duration_s=0.4), 1)
    assert len(list(tmp_path.glob("evaluation-*.npz"))) == 2
