"""benchmarks/study_random_robots.py: the robots it draws are the same for the same seed, inside its
ranges, and scenario files every `--scenario` reads; its verdict is issue 25's rule (within 1.15x, no fall)."""

from __future__ import annotations

from script_support import load_script

from dyretkit.lab.scenario import load_scenario


def test_the_robots_are_the_seeds_within_the_ranges_and_load_as_scenarios(tmp_path):
    study = load_script("benchmarks/study_random_robots.py")
    a, b, c = study.draw_robots(3, 4), study.draw_robots(3, 4), study.draw_robots(4, 4)
    assert a == b and a != c
    for r in a:
        for k, (lo, hi) in study.RANGES.items():
            assert lo - 1e-4 <= r["variation"][k] <= hi + 1e-4
    paths = study.write_robots(a, tmp_path / "robots")
    for r, p in zip(a, paths, strict=True):
        sc = load_scenario(str(p))
        assert sc.name == r["name"] and sc.variation.friction == r["variation"]["friction"]
        assert sc.variation.payload_kg == r["variation"]["payload_kg"] and not sc.is_nominal


def test_the_verdict_is_within_the_limit_and_without_a_fall():
    study = load_script("benchmarks/study_random_robots.py")
    truth = {"mean": {"closed": 0.040, "adapt": 0.040}, "falls": {"closed": 0, "adapt": 0}}
    est = {"mean": {"closed": 0.046, "adapt": 0.0461}, "falls": {"closed": 0, "adapt": 0}}
    v = study.verdict(truth, est)
    assert v["closed"]["ok"] and not v["adapt"]["ok"]  # 1.15 exactly passes, 1.1525 does not
    assert abs(v["adapt"]["ratio"] - 0.0461 / 0.040) < 1e-12
    fell = study.verdict(truth, {**est, "falls": {"closed": 1, "adapt": 0}})
    assert not fell["closed"]["ok"] and fell["closed"]["falls"] == 1
