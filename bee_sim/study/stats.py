"""Cell statistics: mean ± std over a cell's instances, and Wilcoxon rank-sum p-values.

Std is the sample standard deviation (ddof = 1) over the cell's scenarios × runs. The test
is scipy's two-sided Wilcoxon rank-sum (`scipy.stats.ranksums`), as the paper's sec. 5.2,
between the per-instance values of two models in the same cell.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

Metric = Callable[[dict[str, Any]], float]

METRICS: dict[str, Metric] = {
    "pollen": lambda r: r["pollen"],
    "flowers": lambda r: r["flowers"],
    "hd_percent": lambda r: r["hd_percent"],
    "efficiency": lambda r: r["efficiency"],
    "pollen_available": lambda r: r["pollen_available"],
}
LABELS = {"pollen": "pollen", "flowers": "flowers", "hd_percent": "HD%",
          "efficiency": "harvest eff. %", "pollen_available": "pollen available"}


def priority_metric(level: int, what: str = "harvested") -> Metric:
    return lambda r: r[f"priority_{what}"][level]


class Cells:
    """The records of a study, indexed by (model, horizon)."""

    def __init__(self, records: Iterable[dict[str, Any]]):
        self.by: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for r in records:
            self.by.setdefault((r["model"], int(r["horizon"])), []).append(r)
        self.models = list(dict.fromkeys(m for m, _ in self.by))
        self.horizons = sorted({t for _, t in self.by})

    def has(self, model: str, horizon: int) -> bool:
        return (model, horizon) in self.by

    def values(self, model: str, horizon: int, metric: Metric) -> np.ndarray:
        return np.array([metric(r) for r in self.by.get((model, horizon), [])], dtype=float)

    def scenario_means(self, model: str, horizon: int, metric: Metric) -> np.ndarray:
        """One value per scenario (the mean over its runs): the sample to test when the
        runs of a deterministic policy repeat each other."""
        by: dict[Any, list[float]] = {}
        for r in self.by.get((model, horizon), []):
            by.setdefault(r["scenario"], []).append(metric(r))
        return np.array([np.mean(v) for _, v in sorted(by.items())], dtype=float)

    def mean_std(self, model: str, horizon: int, metric: Metric) -> tuple[float, float]:
        v = self.values(model, horizon, metric)
        if not v.size:
            return float("nan"), float("nan")
        return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def ranksum_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided Wilcoxon rank-sum p-value; 1.0 when both samples are one constant."""
    from scipy.stats import ranksums  # slow to import (0.7 s): only when a test is run
    if not a.size or not b.size:
        return float("nan")
    if np.ptp(np.concatenate([a, b])) == 0:
        return 1.0
    return float(ranksums(a, b, alternative="two-sided").pvalue)


def pairs(models: Iterable[str]) -> list[tuple[str, str]]:
    return list(itertools.combinations(list(models), 2))


def format_p(p: float) -> str:
    if p != p:
        return "–"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"
