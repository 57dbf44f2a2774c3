"""Hard presets: how far greedy falls below the MILP oracle on each (docs/presets.md).

    scripts/dev.sh bench bench_presets [--presets window_steps,tight_energy,...]
                                       [--hard-sweep 0,0.3,0.7,1] [--sweep-base default,...]
                                       [--scenarios 10] [--horizons 200,1000] [--seed 1000000]
                                       [--time-limit 60] [--workers 2] [--set key=value ...]

For each preset (and each `flowers.hard_fraction` of the paper's limitation-1 sweep, on the
default world and on windows in steps), on the held-out scenario seeds
seed..seed+scenarios-1, it plays greedy and random in the world and solves the oracle MILP
(knows the failure steps, may adopt orphans; its plan is replayed in the world). It prints
one JSON object: per case and T the three means, greedy and random as a % of the oracle
(paired, over the scenarios the oracle solved), the oracle's largest gap, whether every plan
replayed exactly, and the solve times. The goal: at least two presets of the default size
with greedy >= 5 % below the oracle at every horizon, room for a learned policy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from bee_sim.config import load_config
from bee_sim.core import World, generate, play
from bee_sim.milp import MilpError, SolveOptions, solve_variants
from bee_sim.policies import make_policy

GOAL_PERCENT_BELOW = 5.0
PRESETS = ("window_steps", "tight_energy", "tight_capacity", "tight_resources",
           "failures_together")
HARD_SWEEP = (0.0, 0.3, 0.7, 1.0)


def cases(presets: list[str], sweep: list[float],
          bases: list[str]) -> list[tuple[str, str, dict[str, Any]]]:
    """(name, config file or preset, overrides) of every case the bench runs."""
    out = [(p, p, {}) for p in presets]
    out += [(f"{base}+hard_fraction={h:g}", base, {"flowers.hard_fraction": h})
            for base in bases for h in sweep]
    return out


def one(job: tuple[str, dict[str, Any], int, float]) -> dict[str, Any]:
    """Greedy, random and the oracle on one scenario."""
    preset, overrides, seed, time_limit = job
    cfg = load_config(preset, overrides)
    scenario = generate(cfg, seed)
    row: dict[str, Any] = {"seed": seed, "available": float(scenario.pollen.sum())}
    for name in ("greedy", "random"):
        world = play(World(cfg, [scenario]), make_policy(name, cfg, seed=seed))
        score = world.score(0)
        row[name] = score.pollen
        row[f"{name}_energy_failures"] = score.failures_energy
    t0 = time.perf_counter()
    try:
        oracle = solve_variants(cfg, scenario, ("oracle",),
                                SolveOptions(time_limit=time_limit, threads=1))["oracle"]
    except MilpError as exc:  # no plan within the time limit: reported, not fatal
        row.update(oracle=None, error=str(exc), total_s=time.perf_counter() - t0)
        return row
    row.update(oracle=oracle.pollen, gap=oracle.solution.gap, status=oracle.solution.status,
               matches=oracle.matches, solve_s=oracle.solution.solve_s,
               total_s=time.perf_counter() - t0)
    return row


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over the scenarios; the % of the oracle over those it solved (paired)."""
    solved = [r for r in rows if r["oracle"] is not None]

    def mean(key: str, among: list[dict[str, Any]]) -> float | None:
        return round(float(np.mean([r[key] for r in among])), 1) if among else None

    def pct(key: str) -> float | None:
        o = sum(r["oracle"] for r in solved)
        return round(100.0 * sum(r[key] for r in solved) / o, 2) if o > 0 else None

    ratio = [r["greedy"] / r["oracle"] for r in solved if r["oracle"] > 0]
    return {
        "scenarios": len(rows),
        "available": mean("available", rows),
        "greedy": mean("greedy", rows),
        "random": mean("random", rows),
        "oracle": mean("oracle", solved),
        "greedy_pct_of_oracle": pct("greedy"),
        "greedy_pct_of_oracle_min": round(100.0 * min(ratio), 2) if ratio else None,
        "random_pct_of_oracle": pct("random"),
        "greedy_energy_failures": int(sum(r["greedy_energy_failures"] for r in rows)),
        "oracle_solved": len(solved),
        "oracle_errors": sorted({r["error"] for r in rows if r["oracle"] is None}),
        "oracle_gap_max": round(max(r["gap"] for r in solved), 6) if solved else None,
        "oracle_all_optimal": bool(solved) and all(r["status"] == "optimal" for r in solved),
        "oracle_all_matched": bool(solved) and all(r["matches"] for r in solved),
        "solve_s_mean": round(float(np.mean([r["solve_s"] for r in solved])), 2)
        if solved else None,
        "solve_s_max": round(max(r["solve_s"] for r in solved), 2) if solved else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default=",".join(PRESETS),
                        help="comma-separated config files or presets ('' for none)")
    parser.add_argument("--hard-sweep", default=",".join(f"{h:g}" for h in HARD_SWEEP),
                        help="flowers.hard_fraction values of the sweep ('' for none)")
    parser.add_argument("--sweep-base", default="default,window_steps",
                        help="comma-separated configs the hard_fraction sweep is run on")
    parser.add_argument("--scenarios", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1000000, help="first held-out seed")
    parser.add_argument("--horizons", default="200,1000")
    parser.add_argument("--time-limit", type=float, default=60.0, help="seconds per solve")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="an override applied to every case (repeatable)")
    parser.add_argument("--rows", action="store_true", help="also print every scenario's row")
    args = parser.parse_args()
    presets = [p for p in args.presets.split(",") if p]
    sweep = [float(h) for h in args.hard_sweep.split(",") if h]
    bases = [b for b in args.sweep_base.split(",") if b]
    horizons = [int(t) for t in args.horizons.split(",")]
    seeds = list(range(args.seed, args.seed + args.scenarios))
    extra = dict(_pair(text) for text in args.set)

    jobs, keys = [], []
    for name, preset, overrides in cases(presets, sweep, bases):
        for T in horizons:
            ov = {**overrides, **extra, "env.horizon": T}
            load_config(preset, ov)  # a bad preset or key fails here, before any work
            for seed in seeds:
                jobs.append((preset, ov, seed, args.time_limit))
                keys.append((name, T))
    t0 = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            rows = list(pool.map(one, jobs))
    else:
        rows = [one(job) for job in jobs]
    grouped: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for (name, T), row in zip(keys, rows, strict=True):
        grouped.setdefault(name, {}).setdefault(str(T), []).append(row)
    results = {name: {T: summary(rs) for T, rs in by_t.items()}
               for name, by_t in grouped.items()}
    meeting = [name for name, by_t in results.items()
               if all(s["greedy_pct_of_oracle"] is not None
                      and s["greedy_pct_of_oracle"] <= 100.0 - GOAL_PERCENT_BELOW
                      for s in by_t.values())]
    out: dict[str, Any] = {
        "bench": "presets",
        "seeds": [seeds[0], seeds[-1]],
        "horizons": horizons,
        "time_limit_s": args.time_limit,
        "overrides": extra,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "workers": args.workers},
        "wall_s": round(time.perf_counter() - t0, 1),
        "results": results,
        "goal": {"greedy_below_oracle_pct": GOAL_PERCENT_BELOW,
                 "presets_meeting_at_every_horizon": meeting,
                 "met": len([m for m in meeting if "hard_fraction" not in m]) >= 2},
    }
    if args.rows:
        out["rows"] = [dict(case=name, T=T, **row)
                       for (name, T), row in zip(keys, rows, strict=True)]
    print(json.dumps(out))


def _pair(text: str) -> tuple[str, Any]:
    from bee_sim.schema import parse_override
    return parse_override(text)


if __name__ == "__main__":
    sys.exit(main())
