"""The results table: per configuration the median and IQR of every metric at the final generation (and at
the initial population, the paper's Fig. 5), and the pairwise rank-sum tests, Holm-adjusted.

One long CSV (a `kind` column tells summary rows from pairwise rows) for scripts, one Markdown file for people.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dyretkit.experiment.analysis import Analysis
from dyretkit.experiment.findings import findings_markdown, paper_findings
from dyretkit.experiment.metrics import ALL_METRICS
from dyretkit.experiment.stats import ALPHA, PairTest, pairwise_ranksums, summary
from dyretkit.fsutil import atomic_write_text

CSV_FIELDS = ("section", "generation", "kind", "metric", "config", "other", "n", "median", "q25", "q75", "iqr",
              "statistic", "p", "p_holm", "significant")

# the sections of the table: the final generation (Fig. 4) and the initial population (Fig. 5)
SECTIONS = (("final", None), ("initial", "first"))


@dataclass
class Section:
    """One block of the results table: per-metric summaries of each configuration and their pairwise tests,
    at one generation (or each run's last)."""

    name: str
    generation: int | None  # None: each run's last snapshot
    summaries: dict[str, dict[str, dict]]  # metric -> config -> summary
    tests: dict[str, list[PairTest]]  # metric -> pairwise tests


def _first_generation(an: Analysis) -> int:
    return int(min(r.generations[0] for r in an.runs))


def section(an: Analysis, name: str, generation: int | None, metrics: Sequence[str] = ALL_METRICS) -> Section:
    """Summaries and pairwise tests of every metric at `generation` (None: each run's last snapshot)."""
    sums: dict[str, dict[str, dict]] = {}
    tests: dict[str, list[PairTest]] = {}
    for metric in metrics:
        samples = {c: an.values(c, metric, generation) for c in an.configs}
        sums[metric] = {c: summary(v) for c, v in samples.items()}
        tests[metric] = pairwise_ranksums(samples)
    return Section(name, generation, sums, tests)


def sections(an: Analysis) -> list[Section]:
    """The two blocks the paper's table has: final maps, and the maps after the initial population."""
    return [section(an, "final", None), section(an, "initial", _first_generation(an))]


def _num(x: float, digits: int = 4) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def to_csv(secs: list[Section]) -> str:
    """The results table as CSV (one row per summary and per pairwise test, six significant digits), for
    other tools."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    w.writeheader()
    for s in secs:
        gen = "last" if s.generation is None else str(s.generation)
        for metric, per in s.summaries.items():
            for config, sm in per.items():
                w.writerow({"section": s.name, "generation": gen, "kind": "summary", "metric": metric,
                            "config": config, "n": sm["n"], "median": _num(sm["median"], 6),
                            "q25": _num(sm["q25"], 6), "q75": _num(sm["q75"], 6), "iqr": _num(sm["iqr"], 6)})
            for t in s.tests[metric]:
                w.writerow({"section": s.name, "generation": gen, "kind": "pairwise", "metric": metric,
                            "config": t.a, "other": t.b, "n": f"{t.n_a}/{t.n_b}",
                            "statistic": _num(t.statistic, 6), "p": _num(t.p, 6), "p_holm": _num(t.p_holm, 6),
                            "significant": int(t.significant)})
    return buf.getvalue()


def _p_cell(t: PairTest) -> str:
    return "n/a" if math.isnan(t.p_holm) else f"{t.p_holm:.3g}{t.mark}"


def to_markdown(secs: list[Section], title: str = "Results") -> str:
    """The results table as markdown in the paper's form: median [IQR] per configuration, and the pairwise
    tests with Holm-adjusted p-values."""
    out = [f"# {title}", "",
           "Median [IQR: 25th–75th percentile] over repetitions. Pairwise: two-sided Wilcoxon rank-sum test, "
           f"Holm-adjusted over the pairs of one metric; `*` marks p < {ALPHA:g} (the paper's level).", ""]
    for s in secs:
        where = "each run's final generation" if s.generation is None else f"generation {s.generation}"
        out += [f"## {s.name.capitalize()} ({where})", ""]
        configs = list(next(iter(s.summaries.values())))
        out.append("| metric | " + " | ".join(configs) + " |")
        out.append("|---|" + "---|" * len(configs))
        for metric, per in s.summaries.items():
            cells = [f"{_num(per[c]['median'], 3)} [{_num(per[c]['q25'], 3)}–{_num(per[c]['q75'], 3)}]"
                     if per[c]["n"] else "n/a" for c in configs]
            out.append(f"| {metric} | " + " | ".join(cells) + " |")
        n = {c: next(iter(s.summaries.values()))[c]["n"] for c in configs}
        out += ["", "Runs per configuration: " + ", ".join(f"{c} {n[c]}" for c in configs) + ".", ""]
        metrics = list(s.tests)
        out += ["Holm-adjusted p values (rank-sum, two-sided), one column per metric:", "",
                "| pair | " + " | ".join(metrics) + " |", "|---|" + "---|" * len(metrics)]
        lookup = {m: {(t.a, t.b): t for t in s.tests[m]} for m in metrics}
        for t0 in s.tests[metrics[0]]:
            cells = [_p_cell(lookup[m][(t0.a, t0.b)]) for m in metrics]
            out.append(f"| {t0.a} vs {t0.b} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def write_tables(an: Analysis, csv_path: Path, md_path: Path, title: str = "Results") -> list[Section]:
    """Write the table as CSV (for other tools) and Markdown (with the paper's findings checked under it)."""
    secs = sections(an)
    atomic_write_text(csv_path, to_csv(secs))
    md = to_markdown(secs, title)
    found = findings_markdown(paper_findings(an))
    atomic_write_text(md_path, md + ("\n" + found if found else ""))
    return secs
