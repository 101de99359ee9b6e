"""The paper's four headline findings (§4), checked on an `Analysis` that has the paper's configurations.

Each check compares medians over repetitions, as the paper's curves and box plots do, and says what it
compared, so that docs/reproduction.md can report which findings hold in our simulation and which do not.
Significance is reported separately (results table); a finding here "holds" on medians alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dyretkit.experiment.analysis import Analysis

STATIC = ("simple", "medium", "complex")
INCREMENTAL = ("incremental", "incremental2", "incremental3")


@dataclass(frozen=True)
class Finding:
    """One of the paper's claims, checked against this experiment: holds, fails, or cannot be checked."""

    claim: str
    metric: str
    holds: bool | None  # None: the experiment lacks the configurations to check it
    detail: str


def _median_final(an: Analysis, config: str, metric: str) -> float:
    v = an.values(config, metric)
    return float(np.nanmedian(v)) if np.any(~np.isnan(v)) else float("nan")


def _median_curve(an: Analysis, config: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
    gens, vals = an.curves(config, metric)
    with np.errstate(all="ignore"):
        return gens, np.nanmedian(vals, axis=0)


def precision_order(an: Analysis, metric: str = "precision") -> Finding:
    """The paper's claim that precision falls from Simple to Medium to Complex, tested on final medians
    (`holds` None when a configuration is missing)."""
    claim = "static precision Simple > Medium > Complex"
    if not all(c in an.configs for c in STATIC):
        return Finding(claim, metric, None, "needs simple, medium and complex")
    m = {c: _median_final(an, c, metric) for c in STATIC}
    holds = m["simple"] > m["medium"] > m["complex"]
    return Finding(claim, metric, holds, "final medians " + ", ".join(f"{c} {m[c]:.3f}" for c in STATIC))


def complex_coverage(an: Analysis, metric: str = "coverage") -> Finding:
    """The paper's claim that Complex reaches the highest coverage of the static configurations, tested on
    final medians (`holds` None when a configuration is missing)."""
    claim = "coverage Complex highest among the static configurations"
    if not all(c in an.configs for c in STATIC):
        return Finding(claim, metric, None, "needs simple, medium and complex")
    m = {c: _median_final(an, c, metric) for c in STATIC}
    holds = m["complex"] > max(m["simple"], m["medium"])
    return Finding(claim, metric, holds, "final medians " + ", ".join(f"{c} {m[c]:.3f}" for c in STATIC))


def coverage_after_upgrades(an: Analysis, metric: str = "coverage", window: int = 2) -> list[Finding]:
    """Per incremental configuration and upgrade: median coverage gain per generation over the `window`
    generations after the upgrade against the `window` before it. MAP-Elites coverage growth slows as a
    map fills, so a faster gain after the upgrade is the paper's 'quickly explores more after each upgrade'."""
    out = []
    for config in (c for c in an.configs if c in INCREMENTAL):
        gens, med = _median_curve(an, config, metric)
        ups = sorted({u for r in an.runs if r.config == config for u in r.upgrades})
        for u in ups:
            k = int(np.searchsorted(gens, u))
            w = min(window, k, len(gens) - 1 - k)
            claim = f"{config}: coverage rises faster after the upgrade at generation {u}"
            if k >= len(gens) or gens[k] != u or w < 1:
                out.append(Finding(claim, metric, None, "no snapshots on both sides of the upgrade"))
                continue
            before = (med[k] - med[k - w]) / (gens[k] - gens[k - w])
            after = (med[k + w] - med[k]) / (gens[k + w] - gens[k])
            out.append(Finding(claim, metric, bool(after > before),
                               f"median gain per generation {before:.4f} in the {w} before, {after:.4f} in "
                               f"the {w} after"))
    return out


def incremental_reliability_early(an: Analysis, metric: str = "reliability") -> list[Finding]:
    """Median reliability of each incremental configuration above Complex's, over the first half of the
    generations (after the initial population)."""
    out: list[Finding] = []
    if "complex" not in an.configs:
        return out
    cg, cm = _median_curve(an, "complex", metric)
    for config in (c for c in an.configs if c in INCREMENTAL):
        g, m = _median_curve(an, config, metric)
        common = [x for x in g if x in set(cg)]
        last = common[-1] if common else 0
        early = [x for x in common if 0 < x <= last / 2]
        claim = f"{config}: reliability above Complex early in the run"
        if not early:
            out.append(Finding(claim, metric, None, "no generations to compare"))
            continue
        mi = dict(zip(g.tolist(), m, strict=True))
        mc = dict(zip(cg.tolist(), cm, strict=True))
        above = [x for x in early if mi[x] > mc[x]]
        out.append(Finding(claim, metric, len(above) == len(early),
                           f"above in {len(above)} of {len(early)} generations 1-{early[-1]} (medians at "
                           f"generation {early[-1]}: {mi[early[-1]]:.3f} vs {mc[early[-1]]:.3f})"))
    return out


def paper_findings(an: Analysis) -> list[Finding]:
    """The paper's claims about precision and coverage, each checked on the reference-map metrics and on
    the paper's own metric definitions."""
    out = []
    for prefix in ("", "paper_"):
        out.append(precision_order(an, prefix + "precision"))
        out.append(complex_coverage(an, prefix + "coverage"))
        out += coverage_after_upgrades(an, prefix + "coverage")
        out += incremental_reliability_early(an, prefix + "reliability")
    return out


def findings_markdown(findings: list[Finding]) -> str:
    """The findings as a markdown table for the report, or nothing when none could be tested (a partial
    experiment says nothing rather than n/a everywhere)."""
    if not findings or all(f.holds is None for f in findings):
        return ""
    lines = ["## The paper's findings, on medians", "",
             "| finding | metric | holds | what was compared |", "|---|---|---|---|"]
    for f in findings:
        mark = "n/a" if f.holds is None else ("yes" if f.holds else "no")
        lines.append(f"| {f.claim} | {f.metric} | {mark} | {f.detail} |")
    return "\n".join(lines) + "\n"
