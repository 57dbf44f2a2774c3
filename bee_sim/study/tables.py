"""The paper's Tables 6, 7 and 8 from a study's records, as Markdown and CSV.

Each Markdown table has one row per horizon and one column per model inside each column
group, as the paper lays them out; **bold** marks the best policy (learned or heuristic) of a
group in a row, and † a policy whose mean pollen exceeds the paper MILP's. Below each table
its two-sided Wilcoxon rank-sum p-values, for every pair of policies in every cell. The CSV
files hold the same numbers in long form (one row per horizon and model, or pair and metric).
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..milp import LiteralOptions
from .stats import METRICS, Cells, format_p, pairs, priority_metric, ranksum_p

NAMES = {"random": "Random", "greedy": "Greedy", "ddqn": "DDQN", "pg": "PG",
         "milp_paper": "MILP", "milp_oracle": "MILP oracle", "milp_static": "static plan",
         "milp_paper_literal": "MILP (paper, literal)"}
LITERAL = "milp_paper_literal"
LEVEL_NAMES = {0.99: "High", 0.6: "Medium", 0.3: "Low"}


def name(model: str) -> str:
    return NAMES.get(model, model)


def literal_note() -> str:
    """What the literal MILP's numbers are, for the notes of a table that shows them."""
    return (f"{name(LITERAL)}: the paper's MILP as its sec. 4.9 writes it (harvest variables, "
            f"its five constraint families, every window hard; {LiteralOptions().label}; no "
            f"energy, no offload, no failures). Its pollen is the MILP's own objective, not a "
            f"world score, and it bounds nothing in the world (docs/milp.md).")


@dataclass
class Table:
    title: str
    header: list[str]
    rows: list[list[str]]
    notes: list[str]
    csv_header: list[str]
    csv_rows: list[list[Any]]

    def markdown(self) -> str:
        out = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |",
               "|" + "|".join("---:" for _ in self.header) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in self.rows]
        if self.notes:
            out += ["", *self.notes]
        return "\n".join(out) + "\n"

    def write(self, folder: Path, stem: str) -> list[Path]:
        md, cs = folder / f"{stem}.md", folder / f"{stem}.csv"
        md.write_text(self.markdown())
        with open(cs, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.csv_header)
            w.writerows(self.csv_rows)
        return [md, cs]


class Tables:
    """Builds the tables of one study; `policies` are the models the tests compare."""

    def __init__(self, cells: Cells, policies: list[str], milps: list[str]):
        self.c = cells
        self.policies = [m for m in policies if any(cells.has(m, t) for t in cells.horizons)]
        self.milps = [m for m in milps if any(cells.has(m, t) for t in cells.horizons)]
        self.models = self.policies + self.milps
        self.T = cells.horizons

    # ------------------------------------------------------------------ helpers

    def _group(self, T: int, models: list[str], metric, fmt: Callable[[float, float], str],
               bold: bool = True) -> list[str]:
        stats = {m: self.c.mean_std(m, T, metric) for m in models}
        best = max((stats[m][0] for m in models if m in self.policies
                    and stats[m][0] == stats[m][0]), default=None)
        out = []
        for m in models:
            mean, std = stats[m]
            text = "–" if mean != mean else fmt(mean, std)
            if bold and best is not None and m in self.policies and mean == best \
                    and len(self.policies) > 1:
                text = f"**{text}**"
            out.append(text)
        return out

    def _pvalues(self, title: str, metrics: dict[str, Callable]) -> Table:
        """Per pair and cell: the paper's test over all instances (scenarios x runs), and
        the same test over per-scenario means, which does not count the repeated runs of a
        deterministic policy as independent samples."""
        header = ["T", "pair"] + list(metrics) + [f"{k} (scenario means)" for k in metrics]
        rows, csv_rows = [], []
        for T in self.T:
            for a, b in pairs(self.policies):
                ps = [ranksum_p(self.c.values(a, T, f), self.c.values(b, T, f))
                      for f in metrics.values()]
                qs = [ranksum_p(self.c.scenario_means(a, T, f), self.c.scenario_means(b, T, f))
                      for f in metrics.values()]
                rows.append([str(T), f"{name(a)} vs {name(b)}", *(format_p(p) for p in ps + qs)])
                csv_rows += [[T, a, b, k, p, q] for k, p, q in zip(metrics, ps, qs, strict=True)]
        n = {len(self.c.values(m, T, METRICS["pollen"])) for m in self.policies for T in self.T}
        k = {len(self.c.scenario_means(m, T, METRICS["pollen"])) for m in self.policies
             for T in self.T}
        notes = [(f"Two-sided Wilcoxon rank-sum tests (scipy.stats.ranksums): over the "
                  f"{'/'.join(map(str, sorted(n)))} instances of each model per cell (the "
                  f"paper's protocol), and over its {'/'.join(map(str, sorted(k)))} "
                  f"per-scenario means.")]
        return Table(title, header, rows, notes,
                     ["T", "model_a", "model_b", "metric", "p", "p_scenario_means"], csv_rows)

    def _dagger(self, T: int, model: str) -> str:
        if "milp_paper" not in self.milps or model not in self.policies:
            return ""
        mine = self.c.mean_std(model, T, METRICS["pollen"])[0]
        milp = self.c.mean_std("milp_paper", T, METRICS["pollen"])[0]
        return "†" if mine > milp + 1e-9 else ""

    # ------------------------------------------------------------------ tables

    def table6(self) -> tuple[Table, Table]:
        pm = lambda m, s: f"{m:.1f} ± {s:.1f}"
        one = lambda m, s: f"{m:.1f}"
        header = ["T"] + [f"pollen {name(m)}" for m in self.models] \
            + [f"flowers {name(m)}" for m in self.models] \
            + [f"HD% {name(m)}" for m in self.models]
        rows, csv_rows = [], []
        for T in self.T:
            pollen = self._group(T, self.models, METRICS["pollen"], pm)
            pollen = [p + self._dagger(T, m) for p, m in zip(pollen, self.models, strict=True)]
            rows.append([str(T), *pollen,
                         *self._group(T, self.models, METRICS["flowers"], one),
                         *self._group(T, self.models, METRICS["hd_percent"], one)])
            for m in self.models:
                if not self.c.has(m, T):
                    continue
                vals = [self.c.mean_std(m, T, METRICS[k]) for k in ("pollen", "flowers",
                                                                      "hd_percent")]
                csv_rows.append([T, m, *vals[0], *vals[1], *vals[2],
                                 len(self.c.values(m, T, METRICS["pollen"]))])
        notes = [("Mean ± std over scenarios × runs. **Bold**: best policy per column group; "
                  "†: mean pollen above the paper MILP's (perfect information, no failures).")]
        if LITERAL in self.milps:
            notes.append(literal_note())
        t = Table("Table 6. Pollen harvested (mean ± std), flowers harvested, HD%", header,
                  rows, notes, ["T", "model", "pollen_mean", "pollen_std", "flowers_mean",
                                "flowers_std", "hd_mean", "hd_std", "n"], csv_rows)
        p = self._pvalues("Table 6 p-values", {"pollen": METRICS["pollen"],
                                               "flowers": METRICS["flowers"],
                                               "HD%": METRICS["hd_percent"]})
        return t, p

    def _ratio_members(self, ref: str) -> list[str]:
        """Who is shown as % of `ref`: every policy, and the MILP variants listed after it."""
        later = self.milps[self.milps.index(ref) + 1:]
        return self.policies + later

    def _ratios(self, T: int, ref: str) -> dict[str, float]:
        mean = lambda m: self.c.mean_std(m, T, METRICS["pollen"])[0]
        base = mean(ref)
        return {m: (100 * mean(m) / base if base else float("nan"))
                for m in self._ratio_members(ref)}

    def table7(self) -> tuple[Table, Table]:
        one = lambda m, s: f"{m:.1f}"
        header = ["T"] + [f"eff. % {name(m)}" for m in self.models]
        for ref in self.milps:
            header += [f"% of {name(ref)}: {name(m)}" for m in self._ratio_members(ref)]
        header += [f"HD% {name(m)}" for m in self.models]
        rows, csv_rows = [], []
        for T in self.T:
            row = [str(T), *self._group(T, self.models, METRICS["efficiency"], one)]
            ratios = {ref: self._ratios(T, ref) for ref in self.milps}
            for ref, pct in ratios.items():
                top = max((v for m, v in pct.items() if m in self.policies and v == v),
                          default=None)
                # a static plan is no bound, nor is the literal MILP (it ignores offloads)
                bound = ref in ("milp_paper", "milp_oracle")
                for m, v in pct.items():
                    text = "–" if v != v else f"{v:.1f}" + (" †" if bound and v > 100 + 1e-9
                                                            else "")
                    if m in self.policies and v == top and len(self.policies) > 1:
                        text = f"**{text}**"
                    row.append(text)
            row += self._group(T, self.models, METRICS["hd_percent"], one)
            rows.append(row)
            for m in self.models:
                if self.c.has(m, T):
                    eff = self.c.mean_std(m, T, METRICS["efficiency"])
                    pcts = [ratios.get(r, {}).get(m, "") for r in
                            ("milp_paper", "milp_oracle", "milp_static", LITERAL)]
                    csv_rows.append([T, m, *eff, *pcts,
                                     self.c.mean_std(m, T, METRICS["hd_percent"])[0]])
        notes = [("Harvest eff.: pollen as % of the pollen available (mean over instances). "
                  "% of X: mean pollen as % of X's mean pollen on the same scenarios (the "
                  "paper's \"% of MILP objective\"); †: above 100% of a MILP bound (paper or "
                  "oracle; beating the static plan is expected). **Bold**: best policy.")]
        if LITERAL in self.milps:
            notes.append(literal_note() + " % of it is the paper's \"% of MILP\" read "
                         "literally.")
        t = Table("Table 7. Harvest efficiency, % of each MILP baseline, HD%", header, rows,
                  notes, ["T", "model", "efficiency_mean", "efficiency_std", "pct_of_milp_paper",
                          "pct_of_milp_oracle", "pct_of_milp_static",
                          "pct_of_milp_paper_literal", "hd_mean"], csv_rows)
        p = self._pvalues("Table 7 p-values", {"harvest eff.": METRICS["efficiency"],
                                               "HD%": METRICS["hd_percent"]})
        return t, p

    def table8(self) -> tuple[Table, Table]:
        levels = self._levels()
        header = ["T"]
        for _, rho in levels:
            header += [f"{LEVEL_NAMES.get(rho, rho)} (ρ={rho:g}) {name(m)}" for m in self.models]
        rows, csv_rows = [], []
        for T in self.T:
            row = [str(T)]
            for lv, rho in levels:
                h, a = priority_metric(lv), priority_metric(lv, "available")
                avail = {m: self.c.mean_std(m, T, a)[0] for m in self.models}
                row += [g + f" / {avail[m]:.1f}" if g != "–" else g for g, m in
                        zip(self._group(T, self.models, h, lambda x, s: f"{x:.1f}"),
                            self.models, strict=True)]
                csv_rows.extend([T, m, rho, self.c.mean_std(m, T, h)[0], avail[m]]
                                for m in self.models if self.c.has(m, T))
            rows.append(row)
        notes = [("Flowers harvested / available per scenario (means over instances). "
                  "**Bold**: best policy within each priority group.")]
        t = Table("Table 8. Flowers harvested by priority (harvested / available)", header,
                  rows, notes, ["T", "model", "priority", "harvested_mean", "available_mean"],
                  csv_rows)
        p = self._pvalues("Table 8 p-values", {
            f"{LEVEL_NAMES.get(rho, rho)}": priority_metric(lv) for lv, rho in levels})
        return t, p

    def _levels(self) -> list[tuple[int, float]]:
        """(index, rho) of each priority level, highest first as in the paper."""
        for recs in self.c.by.values():
            rhos = recs[0]["priorities"]
            return sorted(enumerate(rhos), key=lambda x: -x[1])
        return []
