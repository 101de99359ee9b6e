"""Hypothesis profiles, and no silent skips in CI.

CI runs `HYPOTHESIS_PROFILE=ci`: derandomised, so main's verdict depends on the change and not on which
random inputs a run happened to draw. Locally the default profile draws fresh inputs each run, which is how
the fuzzers keep finding new cases (run them more with `pytest --hypothesis-seed=N`).

With CI=true every skipped test is reported as a failure: a test that skips because a tool (gcc) or a
package is missing proves nothing, and a green CI must mean every test ran (docs/testing.md).

CI runs the suite on two workers (`pytest -n 2`, pytest-xdist, `--dist loadgroup` from pyproject.toml). Two
kinds of test are kept together (docs/testing.md, "Running in parallel"): every test of a file that shares
a module- or class-scoped fixture runs on one worker, so the fixture is computed once and not once per
worker; every test marked `realtime` (its outcome depends on wall-clock scheduling) runs on one worker,
one after another, so two real-time loops never compete with each other for the two cores.
"""

import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


REALTIME_GROUP = "realtime"


def _shares_a_fixture(item: pytest.Item) -> bool:
    info = getattr(item, "_fixtureinfo", None)  # pytest's own record of what the test requests
    if info is None:
        return False
    return any(d.scope in ("module", "class", "package") for defs in info.name2fixturedefs.values()
               for d in defs)


def xdist_group_of(item: pytest.Item) -> str | None:
    """The worker group a test joins: `realtime`, its file's (it shares a fixture with its file), or none."""
    if item.get_closest_marker("realtime") is not None:
        return REALTIME_GROUP
    if _shares_a_fixture(item):
        return item.nodeid.split("::", 1)[0]
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        group = None if item.get_closest_marker("xdist_group") else xdist_group_of(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))


# the directory every xdist worker of one run sees, set on each worker by the fixture below
SHARED_DIR_ENV = "DYRETKIT_TEST_SHARED_DIR"


@pytest.fixture(scope="session", autouse=True)
def _worker_shared_dir(tmp_path_factory: pytest.TempPathFactory) -> None:
    """On an xdist worker, name the run's directory that every worker sees (tests/worker_cache.py)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ[SHARED_DIR_ENV] = str(tmp_path_factory.getbasetemp().parent)


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and in_ci() and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped in CI (CI=true), which counts as a failure: {reason}"
