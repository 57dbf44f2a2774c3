"""The paper's MILP as written (bee_sim/milp/literal.py) against the paper's MILP line.

    python bench/bench_milp_literal.py [--seeds 1000000-1000009] [--horizons 100,...,1000]
        [--capacities none,total,overshoot,partial] [--tasks own,any]
        [--any-horizons 100,...] [--solver highs] [--time-limit 10]

At the study's world (config/default.yaml with flowers.hard_fraction = 1.0, the all-hard
setting of config/experiment.yaml) it solves the literal MILP under each capacity reading and
task-set reading, and prints one JSON object: the mean literal objective per horizon (and
what the world gives when its plan is replayed, harvests only), the paper's MILP column
(Table 6) beside it, how far each reading is from that column, and greedy's mean pollen on
the same scenarios as % of each reading. The literal objective is the MILP's own number,
not a world score (docs/milp.md, "The paper's MILP as written").
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bee_sim.config import load_config
from bee_sim.core import World, generate, play
from bee_sim.milp import SolveOptions
from bee_sim.milp.literal import CAPACITIES, LiteralOptions, replay_literal, solve_literal
from bee_sim.policies import make_policy
from bee_sim.study.paper import TABLE6

OVERRIDES = {"flowers.hard_fraction": 1.0}
STUDY = Path(__file__).resolve().parents[1] / "results" / "paper" / "table6.csv"
BAND = (970.0, 1100.5)     # the paper's MILP line: "≈ 970 – 1,100 units" (Fig. 3, Table 6)


def _ints(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
    return out


def committed_study(path: Path, horizons: list[int]) -> dict[str, dict[int, float]]:
    """Mean pollen per model and horizon of the committed all-hard study (its Table 6 CSV:
    the same seeds and world, 30 instances per cell), for the models this bench does not
    run (the learned ones need torch and their checkpoints)."""
    if not path.is_file():
        return {}
    out: dict[str, dict[int, float]] = {}
    for row in csv.DictReader(path.read_text().splitlines()):
        if int(row["T"]) in horizons:
            out.setdefault(row["model"], {})[int(row["T"])] = round(float(row["pollen_mean"]),
                                                                     2)
    return out


def greedy(cfg, scenarios) -> list[float]:
    world = play(World(cfg, scenarios), make_policy("greedy", cfg))
    return [world.score(k).pollen for k in range(len(scenarios))]


def literal_cell(cfg, scenarios, reading: LiteralOptions, options: SolveOptions) -> dict:
    vals, replay, gaps, times, optimal = [], [], [], [], 0
    for s in scenarios:
        lit = solve_literal(cfg, s, reading, options)
        sol = lit.solution
        vals.append(sol.pollen)
        gaps.append(sol.gap)
        times.append(sol.build_s + sol.solve_s)
        optimal += sol.optimal
        score, _ = replay_literal(cfg, s, lit)
        replay.append(float("nan") if score is None else score.pollen)
    return {"mean": round(float(np.mean(vals)), 2), "std": round(float(np.std(vals, ddof=1)), 2)
            if len(vals) > 1 else 0.0, "min": float(np.min(vals)), "max": float(np.max(vals)),
            "optimal": f"{optimal}/{len(vals)}", "max_gap": round(float(np.max(gaps)), 5),
            "replay_mean": round(float(np.nanmean(replay)), 2),
            "seconds_max": round(float(np.max(times)), 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1000000-1000009")
    parser.add_argument("--horizons", default=",".join(str(t) for t in range(100, 1001, 100)))
    parser.add_argument("--capacities", default=",".join(CAPACITIES))
    parser.add_argument("--tasks", default="own,any")
    parser.add_argument("--any-horizons", default="",
                        help="horizons for tasks=any (default: all; its overshoot solves "
                             "run to the time limit, 10 s each)")
    parser.add_argument("--solver", default="highs")
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--study", default=str(STUDY),
                        help="a study's table6.csv, for its models' pollen as %% of each "
                             "reading (default: the committed all-hard study)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    seeds, horizons = _ints(args.seeds), _ints(args.horizons)
    any_horizons = [t for t in _ints(args.any_horizons) if t in horizons] \
        if args.any_horizons else horizons
    capacities, task_sets = args.capacities.split(","), args.tasks.split(",")
    options = SolveOptions(solver=args.solver, time_limit=args.time_limit, threads=1)
    literal: dict[str, dict[int, dict]] = {}
    greedy_mean: dict[int, float] = {}
    for T in horizons:
        cfg = load_config("default", {**OVERRIDES, "env.horizon": T})
        scenarios = [generate(cfg, s) for s in seeds]
        greedy_mean[T] = round(float(np.mean(greedy(cfg, scenarios))), 2)
        for tasks in task_sets:
            if tasks == "any" and T not in any_horizons:
                continue
            for cap in capacities:
                key = f"{tasks}/{cap}"
                literal.setdefault(key, {})[T] = cell = literal_cell(
                    cfg, scenarios, LiteralOptions(cap, tasks), options)
                print(json.dumps({"T": T, "reading": key, **cell}), file=sys.stderr,
                      flush=True)
    paper = {T: TABLE6[T][2] for T in horizons if T in TABLE6}
    match, greedy_pct = {}, {}
    for key, cells in literal.items():
        common = [T for T in cells if T in paper]
        diff = [cells[T]["mean"] - paper[T] for T in common]
        match[key] = {
            "mean_diff": round(float(np.mean(diff)), 1),
            "mean_abs_diff": round(float(np.mean(np.abs(diff))), 1),
            "max_abs_diff": round(float(np.max(np.abs(diff))), 1),
            "mean_ratio_pct": round(float(np.mean([100 * cells[T]["mean"] / paper[T]
                                                   for T in common])), 1),
            "range": [min(c["mean"] for c in cells.values()),
                      max(c["mean"] for c in cells.values())],
            "in_paper_band": sum(BAND[0] <= cells[T]["mean"] <= BAND[1] for T in cells),
            "horizons": len(cells)}
        greedy_pct[key] = {T: round(100 * greedy_mean[T] / c["mean"], 1) if c["mean"] else None
                           for T, c in cells.items()}
    best = min(match, key=lambda k: (match[k]["horizons"] < len(paper),
                                     match[k]["mean_abs_diff"])) if match else None
    study = committed_study(Path(args.study), horizons)
    study_pct = {m: {key: {T: round(100 * v[T] / cells[T]["mean"], 1) for T in cells if T in v
                           and cells[T]["mean"]} for key, cells in literal.items()}
                 for m, v in study.items() if m in ("ddqn", "pg", "milp_paper")}
    print(json.dumps({
        "bench": "milp_literal",
        "config": "default", "overrides": OVERRIDES, "seeds": [seeds[0], seeds[-1]],
        "horizons": horizons, "solver": args.solver, "time_limit": args.time_limit,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "paper_milp": paper,
        "literal": literal,
        "greedy_pollen": greedy_mean,
        "greedy_pct_of_literal": greedy_pct,
        "paper_pg_pct_of_paper_milp_T800": round(100 * TABLE6[800][1][0] / TABLE6[800][2], 1),
        "committed_study": {"source": args.study, "pollen": study,
                            "pct_of_literal": study_pct},
        "match": match,
        "closest_reading": best,
        "wall_s": round(time.perf_counter() - t0, 1),
    }))


if __name__ == "__main__":
    main()
