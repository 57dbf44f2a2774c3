"""MILP speed: build and solve time, status and gap per horizon, CBC and HiGHS in one run.

    scripts/dev.sh bench bench_milp [--config default] [--seeds 7] [--horizons 100,...,1000]
                                    [--variants paper,oracle] [--time-limit 60] [--study]

Prints one JSON object. The goal is the T = 1000 default scenario (seed 7) built and
solved to optimality in at most 30 s (`build_s + solve_s`; `tiebreak_s` is the paper plan's
optional second stage, docs/milp.md). `--study` also times the full default study
(`bee-sim evaluate --config experiment --fresh`, every core) into a scratch folder; that
takes minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pulp

from bee_sim.config import load_config
from bee_sim.core import generate
from bee_sim.milp import SOLVERS, SolveOptions, solve

GOAL_S = 30.0


def _cpu() -> float:
    """CPU seconds of this process and its finished children (CBC runs as a child), so a
    timing taken on a busy machine can be told apart from the solver's own work."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def bench(cfg_name: str | None, horizons: list[int], seeds: list[int], variants: list[str],
          time_limit: float) -> list[dict]:
    rows = []
    for T in horizons:
        cfg = load_config(cfg_name, {"env.horizon": T})
        for seed in seeds:
            scenario = generate(cfg, seed)
            for variant in variants:
                for solver in SOLVERS:
                    t0, c0 = time.perf_counter(), _cpu()
                    sol = solve(cfg, scenario, variant,
                                SolveOptions(solver=solver, time_limit=time_limit))
                    rows.append({"T": T, "seed": seed, "variant": variant, "solver": solver,
                                 "status": sol.status, "objective": sol.objective,
                                 "bound": round(sol.bound, 6),
                                 "gap": None if math.isinf(sol.gap) else round(sol.gap, 6),
                                 "build_s": round(sol.build_s, 3),
                                 "solve_s": round(sol.solve_s, 3),
                                 "tiebreak_s": round(sol.tiebreak_s, 3),
                                 "total_s": round(time.perf_counter() - t0, 3),
                                 "cpu_s": round(_cpu() - c0, 3),
                                 "vars": sol.n_vars, "binaries": sol.n_binaries,
                                 "constraints": sol.n_constraints})
                    print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return rows


def time_study() -> dict:
    with tempfile.TemporaryDirectory(prefix="bee_study_") as out:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "bee_sim.cli", "evaluate", "--config",
                               "experiment", "--fresh", "--quiet", "--out", out],
                              capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        meta = {}
        if proc.returncode == 0:
            meta = json.loads((Path(out) / "study.json").read_text())
    return {"wall_s": round(wall, 1), "rc": proc.returncode, "workers": meta.get("workers"),
            "cells": meta.get("cells_run"), "skipped": meta.get("skipped"),
            "error": proc.stderr.strip().splitlines()[-1] if proc.returncode else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None, help="config or preset (default: default)")
    parser.add_argument("--seeds", default="7", help="comma-separated scenario seeds")
    parser.add_argument("--horizons", default=",".join(str(t) for t in range(100, 1001, 100)))
    parser.add_argument("--variants", default="paper,oracle")
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--study", action="store_true", help="also time the full study")
    args = parser.parse_args()
    horizons = [int(t) for t in args.horizons.split(",")]
    rows = bench(args.config, horizons, [int(s) for s in args.seeds.split(",")],
                 args.variants.split(","), args.time_limit)
    at_goal = [r for r in rows if r["T"] == 1000 and r["variant"] == "paper"]
    result = {
        "bench": "milp",
        "config": load_config(args.config).source,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "pulp": pulp.__version__},
        "solves": rows,
        "goal": {"T1000_paper_optimal_within_s": GOAL_S,
                 "met": bool(at_goal) and all(r["status"] == "optimal"
                                              and r["build_s"] + r["solve_s"] <= GOAL_S
                                              for r in at_goal)},
    }
    if args.study:
        result["study"] = time_study()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
