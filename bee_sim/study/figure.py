"""Figure 3 (and the same plot for other metrics): a metric against the horizon T.

Each policy is a solid line with a ±1 std band over its instances; the MILP variants are
dashed; for pollen, the mean pollen available per scenario is the black reference line.
Drawn with matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .stats import LABELS, METRICS, Cells
from .tables import name

FILES = {"pollen": "figure3.png", "efficiency": "figure_efficiency.png",
         "hd_percent": "figure_hd_percent.png", "flowers": "figure_flowers.png"}


def plot(cells: Cells, metric: str, policies: list[str], milps: list[str], path: Path,
         title: str) -> Path:
    import matplotlib as mpl  # slow to import (0.4 s): only when a figure is drawn
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    f = METRICS[metric]
    T = np.array(cells.horizons)
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, m in enumerate(policies + milps):
        got = [t for t in T if cells.has(m, t)]
        if not got:
            continue
        stats = np.array([cells.mean_std(m, t, f) for t in got])
        color = colors[k % len(colors)]
        dashed = m in milps
        ax.plot(got, stats[:, 0], "--" if dashed else "-", marker="o", ms=3, color=color,
                label=name(m))
        if not dashed or stats[:, 1].any():
            ax.fill_between(got, stats[:, 0] - stats[:, 1], stats[:, 0] + stats[:, 1],
                            color=color, alpha=0.08 if dashed else 0.2, linewidth=0)
    if metric == "pollen":
        ref = [t for t in T if any(cells.has(m, t) for m in policies + milps)]
        avail = [np.mean([cells.mean_std(m, t, METRICS["pollen_available"])[0]
                          for m in policies + milps if cells.has(m, t)]) for t in ref]
        ax.plot(ref, avail, "-", color="black", lw=1.5, label="pollen available (mean)")
    ax.set_xlabel("horizon T (timesteps)")
    ax.set_ylabel(LABELS[metric] + (" per episode" if metric == "pollen" else ""))
    ax.set_title(title, fontsize=10)
    ax.set_xticks(T)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
