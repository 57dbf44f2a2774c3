"""The larger worlds of the paper's limitation 4: speed, greedy and learned pollen, the MILP.

    scripts/dev.sh bench bench_large [--presets large_40,large_160] [--scenarios 3]
                                     [--seed 1000000] [--policies greedy,hdrl]
                                     [--checkpoint PRESET=PATH ...] [--milp]
                                     [--solver highs] [--time-limit 60]

For each preset, on the held-out scenario seeds seed..seed+scenarios-1, in process, it plays
each policy over the preset's own horizon and prints one JSON object:
  policies   per policy: mean pollen, per-scenario pollen, bees lost to empty batteries,
             harvest attempts after a hard window (late), invalid actions; for a learned
             policy its ratio to greedy (paired) and the checkpoint it loaded;
  speed      of greedy's episodes: env steps/s (only `World.step` timed), greedy's own ms
             per step (`act`), and whole-episode steps/s;
  milp       with --milp, on the first scenario: the paper and oracle variants' plan pollen,
             bound, gap, status and build/solve seconds, and greedy's pollen as a share of the
             oracle's bound (no policy, knowing the failures or not, can store more).
A learned policy needs a checkpoint trained in the preset's world (grid and task slots):
`hdrl` loads checkpoints/hdrl_<preset>.onnx unless --checkpoint names one; without one it is
reported as skipped, not left out silently.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bee_sim.config import load_config
from bee_sim.core import World, generate
from bee_sim.milp import MilpError, SolveOptions, solve_variants
from bee_sim.policies import make_policy, takes_checkpoint

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ("large_40", "large_160")


def default_checkpoint(policy: str, preset: str) -> Path:
    return ROOT / "checkpoints" / f"{policy}_{preset}.onnx"


def episode(cfg, scenario, policy) -> tuple[Any, float, float, int]:
    """Play one scenario; -> (score, seconds in World.step, seconds in act, steps)."""
    world = World(cfg, [scenario])
    step_s = act_s = 0.0
    while world.t < world.horizon:
        t0 = time.perf_counter()
        actions, claims = policy.act(world.obs)
        t1 = time.perf_counter()
        world.step(actions, claims)
        t2 = time.perf_counter()
        act_s += t1 - t0
        step_s += t2 - t1
    return world.score(0), step_s, act_s, world.horizon


def bench_preset(preset: str, args: argparse.Namespace,
                 checkpoints: dict[str, str]) -> dict[str, Any]:
    cfg = load_config(preset)
    seeds = list(range(args.seed, args.seed + args.scenarios))
    scenarios = [generate(cfg, s) for s in seeds]
    out: dict[str, Any] = {"grid": cfg.env.grid, "bees": cfg.env.bees,
                           "flowers": cfg.env.flowers, "horizon": cfg.env.horizon,
                           "seeds": seeds, "policies": {}}
    warm = World(cfg, scenarios[:1])   # the compiled kernels load on first use: not timed
    greedy = make_policy("greedy", cfg)
    for _ in range(3):
        warm.step(*greedy.act(warm.obs))
    greedy_pollen: list[float] | None = None
    for name in args.policies:
        ckpt = None
        if takes_checkpoint(name):
            ckpt = checkpoints.get(preset) or str(default_checkpoint(name, preset))
            if not Path(ckpt).is_file():
                out["policies"][name] = {"skipped": f"no checkpoint {ckpt}"}
                continue
        pollen, energy, late, invalid = [], 0, 0, 0
        step_s = act_s = wall = 0.0
        steps = 0
        for seed, sc in zip(seeds, scenarios, strict=True):
            policy = make_policy(name, cfg, seed=seed, checkpoint=ckpt)
            t0 = time.perf_counter()
            score, s_s, a_s, n = episode(cfg, sc, policy)
            wall += time.perf_counter() - t0
            step_s, act_s, steps = step_s + s_s, act_s + a_s, steps + n
            pollen.append(score.pollen)
            energy += score.failures_energy
            late += score.late_harvests
            invalid += score.invalid_actions
        row: dict[str, Any] = {"mean_pollen": round(float(np.mean(pollen)), 2),
                               "pollen": pollen, "energy_failures": energy,
                               "late_harvests": late, "invalid_actions": invalid,
                               "act_ms_per_step": round(1000 * act_s / steps, 3),
                               "episode_steps_per_s": round(steps / wall, 1)}
        if ckpt:
            row["checkpoint"] = os.path.relpath(ckpt, ROOT)
        if name == "greedy":
            greedy_pollen = pollen
            out["speed"] = {"env_steps_per_s": round(steps / step_s, 1),
                            "greedy_act_ms_per_step": row["act_ms_per_step"],
                            "episode_steps_per_s": row["episode_steps_per_s"]}
        elif greedy_pollen is not None:
            row["of_greedy"] = round(sum(pollen) / sum(greedy_pollen), 4)
        out["policies"][name] = row
    if args.milp:
        out["milp"] = bench_milp(cfg, scenarios[0], seeds[0], args, greedy_pollen)
    return out


def bench_milp(cfg, scenario, seed: int, args: argparse.Namespace,
               greedy_pollen: list[float] | None) -> dict[str, Any]:
    options = SolveOptions(solver=args.solver, time_limit=args.time_limit)
    try:
        results = solve_variants(cfg, scenario, ("paper", "oracle"), options)
    except MilpError as exc:
        return {"seed": seed, "error": str(exc)}
    out: dict[str, Any] = {"seed": seed, "solver": args.solver, "time_limit": args.time_limit}
    for name, res in results.items():
        s = res.solution
        out[name] = {"pollen": res.pollen, "bound": s.bound, "status": s.status,
                     "gap": None if not np.isfinite(s.gap) else round(s.gap, 4),
                     "build_s": round(s.build_s, 1), "solve_s": round(s.solve_s, 1),
                     "matches": res.matches}
    if greedy_pollen:
        out["greedy_of_oracle_bound"] = round(greedy_pollen[0] / results["oracle"].solution.bound,
                                              4)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--scenarios", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1000000, help="first held-out seed")
    ap.add_argument("--policies", default="greedy,hdrl")
    ap.add_argument("--checkpoint", action="append", default=[], metavar="PRESET=PATH",
                    help="the learned policy's checkpoint for a preset")
    ap.add_argument("--milp", action="store_true", help="also solve the MILP (first scenario)")
    ap.add_argument("--solver", default="highs")
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per solve")
    args = ap.parse_args(argv)
    args.policies = [p for p in args.policies.split(",") if p]
    if "greedy" in args.policies:   # first: the learned policies' ratios are to it
        args.policies = ["greedy", *(p for p in args.policies if p != "greedy")]
    checkpoints = dict(c.split("=", 1) for c in args.checkpoint)
    t0 = time.perf_counter()
    result = {"bench": "large", "host": {"python": platform.python_version(),
                                         "cpus": os.cpu_count(),
                                         "load_at_start": round(os.getloadavg()[0], 2)},
              "presets": {p: bench_preset(p, args, checkpoints)
                          for p in args.presets.split(",") if p}}
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    json.dump(result, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
