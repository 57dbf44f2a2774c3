"""Write a study's results into its run folder, and publish them on request.

`write_results` fills the run folder (`<out>`, e.g. runs/study/paper, beside the cell cache
`<out>/cells/`); `publish` copies what it wrote, and nothing else, to the committed
results/<name>/ (`bee-sim evaluate --publish`):

    <out>/report.md            every table, its p-values, the figure, notes, how it was run
    <out>/table{6,7,8}.md|csv  the paper's tables; table{6,7,8}_pvalues.md|csv
    <out>/beside_the_paper.md|csv  our pollen beside the paper's published numbers
    <out>/figure3.png          pollen vs T (and figure_<metric>.png for other figures)
    <out>/instances.csv        one row per model, horizon, scenario and run
    <out>/milp_solves.csv      status, objective, bound, gap and time of every MILP solve
    <out>/recordings.md        recorded runs as % of each MILP variant (when any exist)
    <out>/study.json           the experiment, wall time, cells run and cached, skipped models
"""

from __future__ import annotations

import csv
import json
import platform
import shutil
import time
from pathlib import Path
from typing import Any

from .figure import FILES, plot
from .paper import beside_the_paper
from .runner import StudyRun
from .spec import Experiment
from .stats import Cells
from .tables import Tables, name

_FLAT = ("model", "horizon", "scenario", "run", "pollen", "pollen_available", "pollen_lost",
         "flowers", "hd_percent", "efficiency", "hard_in_window", "hard_total", "failures",
         "failures_energy", "orphans", "orphans_adopted", "orphans_harvested",
         "invalid_actions")


def write_results(exp: Experiment, run: StudyRun, out: Path, command: str,
                  recordings: list[dict[str, Any]] | None = None) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    cells = Cells(run.records)
    policies = [m for m in exp.policy_models if m not in run.skipped]
    milps = [m for m in exp.models if m.startswith("milp_")]
    tables = Tables(cells, policies, milps)
    written: list[Path] = []
    sections = []
    for stem, (table, pvals) in (("table6", tables.table6()), ("table7", tables.table7()),
                                 ("table8", tables.table8())):
        written += table.write(out, stem)
        sections.append(table.markdown())
        if len(tables.policies) > 1:
            written += pvals.write(out, f"{stem}_pvalues")
            sections.append(pvals.markdown())
    paper = beside_the_paper(cells, tables.models)
    written += paper.write(out, "beside_the_paper")
    sections.append(paper.markdown())
    figures = []
    env = exp.env_config + "".join(f", {k}={v}" for k, v in exp.overrides)
    for metric in exp.figures:
        path = plot(cells, metric, tables.policies, tables.milps, out / FILES[metric],
                    f"{exp.name}: {metric} vs horizon ({env}); {exp.scenarios} scenarios × "
                    f"{exp.runs} runs, ±1 std")
        written.append(path)
        figures.append(path.name)
    written.append(_instances(out / "instances.csv", run.records))
    solves = [r for r in run.records if "solve_s" in r]
    if solves:
        written.append(_solves(out / "milp_solves.csv", solves))
    if recordings:
        written.append(_recordings(out / "recordings.md", recordings))
    meta = {"experiment": exp.to_dict(), "command": command, "wall_s": run.wall_s,
            "workers": run.workers, "backend": run.backend, "nodes": run.nodes,
            "cells_run": run.cells_run,
            "cells_cached": run.cells_cached, "skipped": run.skipped,
            "cell_seconds": run.cell_seconds, "python": platform.python_version(),
            "machine": platform.machine(), "finished": time.strftime("%Y-%m-%d %H:%M:%S")}
    (out / "study.json").write_text(json.dumps(meta, indent=2, default=str))
    written.append(out / "study.json")
    report = _report(exp, run, command, sections, figures, solves, recordings)
    (out / "report.md").write_text(report)
    written.append(out / "report.md")
    return written


def publish(files: list[Path], dest: Path) -> list[Path]:
    """Copy `files` (what `write_results` wrote) into `dest`; returns the copies. A file that
    already is its own copy (`dest` is the run folder) stays as it is."""
    dest.mkdir(parents=True, exist_ok=True)
    copies = []
    for f in files:
        target = dest / f.name
        if target.resolve() != f.resolve():
            shutil.copy2(f, target)
        copies.append(target)
    return copies


def _instances(path: Path, records: list[dict]) -> Path:
    levels = max((len(r["priorities"]) for r in records), default=0)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(_FLAT) + [f"priority{k}_harvested" for k in range(levels)]
                   + [f"priority{k}_available" for k in range(levels)])
        for r in records:
            w.writerow([r[k] for k in _FLAT] + r["priority_harvested"] + r["priority_available"])
    return path


def _solves(path: Path, solves: list[dict]) -> Path:
    keys = ("model", "horizon", "scenario", "status", "objective", "bound", "gap", "solve_s",
            "matches", "pollen")
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        w.writerows([[r[k] for k in keys] for r in solves])
    return path


def _recordings(path: Path, recs: list[dict]) -> Path:
    variants = next((list(r["percent"]) for r in recs if "percent" in r), [])
    lines = ["### Recorded runs as % of each MILP variant", "",
             "| recording | policy | T | pollen | "
             + " | ".join(f"% of {v}" for v in variants) + " |",
             "|---|---|---:|---:|" + "---:|" * len(variants)]
    for r in recs:
        if "error" in r:
            lines.append(f"| {r['path']} | – | – | – | {r['error']} |")
            continue
        pct = " | ".join("–" if p is None else f"{p:.1f}" for p in r["percent"].values())
        lines.append(f"| {r['path']} | {r['policy']} | {r['horizon']} | {r['pollen']:.1f} | "
                     f"{pct} |")
    path.write_text("\n".join(lines) + "\n")
    return path


def _report(exp: Experiment, run: StudyRun, command: str, sections: list[str],
            figures: list[str], solves: list[dict], recordings: list[dict] | None) -> str:
    env = exp.env_config + "".join(f", {k}={v}" for k, v in exp.overrides)
    lines = [f"# Study `{exp.name}`", "",
             f"- command: `{command}`",
             (f"- environment: `{env}`; horizons {', '.join(map(str, exp.horizons))}; "
              f"{exp.scenarios} held-out scenarios (seeds {exp.seed}…"
              f"{exp.seed + exp.scenarios - 1}) × {exp.runs} runs per cell"),
             f"- models: {', '.join(name(m) for m in exp.models if m not in run.skipped)}",
             (f"- this run: {run.wall_s:.1f} s wall on "
              + (f"a Ray cluster of {len(run.nodes)} node(s), {run.workers} CPUs, "
                 if run.backend == "ray" else f"{run.workers} worker(s), ") +
              f"{run.cells_run} cells run, {run.cells_cached} from the cache; the cells' "
              f"own times add up to {sum(run.cell_seconds.values()):.0f} s")]
    for m, why in run.skipped.items():
        lines.append(f"- **{name(m)} not available, left out**: {why}")
    if solves:
        worst = max(solves, key=lambda r: r["solve_s"])
        not_opt = [r for r in solves if r["status"] != "optimal"]
        mism = [r for r in solves if not r["matches"]]
        lines.append(f"- MILP ({exp.milp.solver}, time limit {exp.milp.time_limit:g} s): "
                     f"{len(solves)} results, slowest solve {worst['solve_s']:.2f} s "
                     f"({worst['model']} T={worst['horizon']}); "
                     f"{len(not_opt)} not proven optimal; {len(mism)} plans whose replay "
                     f"differs from the MILP objective")
    lines += ["", *sections]
    for f in figures:
        lines += [f"![{f}]({f})", ""]
    if recordings:
        lines += ["See recordings.md for recorded runs against the MILP variants.", ""]
    return "\n".join(lines) + "\n"
