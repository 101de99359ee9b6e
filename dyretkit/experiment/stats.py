"""Pairwise comparisons as the paper's Fig. 4 makes them: Wilcoxon rank-sum test between every pair of
configurations, p values adjusted for the number of pairs with Holm's step-down method, significance marked
with an asterisk at p < 0.001.

Holm is written here (statsmodels is not a dependency): sort the m p values ascending, multiply the i-th
smallest (i = 1..m) by m - i + 1, make the sequence non-decreasing by a running maximum, cap at 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

ALPHA = 0.001  # the paper's significance level (Fig. 4 caption)


def holm(pvalues: ArrayLike) -> np.ndarray:
    """Holm-adjusted p values, in the order given. NaN p values (no test possible) stay NaN and do not
    count towards m."""
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    ok = ~np.isnan(p)
    m = int(ok.sum())
    if m == 0:
        return out
    idx = np.flatnonzero(ok)
    order = idx[np.argsort(p[idx], kind="stable")]
    scaled = p[order] * (m - np.arange(m))
    out[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    return out


@dataclass(frozen=True)
class PairTest:
    """One pairwise comparison of two configurations on one metric (rank-sum test, Holm-corrected p)."""

    a: str
    b: str
    n_a: int
    n_b: int
    statistic: float  # rank-sum z statistic of a against b (positive: a tends higher)
    p: float  # two-sided, unadjusted
    p_holm: float

    @property
    def significant(self) -> bool:
        """Holm-adjusted p below the paper's level: the adjusted value, so testing every pair does not inflate
        the false positives."""
        return bool(self.p_holm < ALPHA)

    @property
    def mark(self) -> str:
        """The table's significance mark, the paper's `*`."""
        return "*" if self.significant else ""


def pairwise_ranksums(samples: dict[str, np.ndarray]) -> list[PairTest]:
    """Every pair (in the dict's order), rank-sum tested and Holm-adjusted over all pairs. NaN values in a
    sample are dropped; a pair with an empty side gets NaN p values."""
    clean = {k: np.asarray(v, dtype=np.float64) for k, v in samples.items()}
    clean = {k: v[~np.isnan(v)] for k, v in clean.items()}
    pairs = list(combinations(clean, 2))
    stat = np.full(len(pairs), np.nan)
    p = np.full(len(pairs), np.nan)
    for i, (a, b) in enumerate(pairs):
        if clean[a].size and clean[b].size:
            res = stats.ranksums(clean[a], clean[b], alternative="two-sided")
            stat[i], p[i] = float(res.statistic), float(res.pvalue)
    adj = holm(p)
    return [PairTest(a, b, clean[a].size, clean[b].size, float(stat[i]), float(p[i]), float(adj[i]))
            for i, (a, b) in enumerate(pairs)]


def summary(values: ArrayLike) -> dict[str, float]:
    """Median and quartiles (NaN dropped): what the box plots and the table show."""
    v = np.asarray(values, dtype=np.float64)
    v = v[~np.isnan(v)]
    if v.size == 0:
        return {"n": 0, "median": float("nan"), "q25": float("nan"), "q75": float("nan"), "iqr": float("nan")}
    q25, med, q75 = np.percentile(v, [25, 50, 75])
    return {"n": int(v.size), "median": float(med), "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25)}
