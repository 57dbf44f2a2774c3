"""Learners: decision latency of one agent, training throughput (from the run logs), and
quality at T = 100, 400, 800 on held-out scenarios for ddqn, pg, greedy and random.
Prints one JSON object (and writes it to --out).

    python bench/bench_learners.py [--runs runs] [--horizons 100 400 800]
                                   [--out out/bench_learners.json]

Held-out scenarios are the study's (config/experiment.yaml): seed, seed + 1, ... (10 of
them, Table 5's `scenarios`), never used in training or validation. The world is the default
one (config/default.yaml).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import torch

from bee_agents.config import ALGOS as LEARNED
from bee_sim.config import config_dir, load_config
from bee_sim.core import World, generate, play
from bee_sim.policies import make_policy
from bee_sim.study.spec import load_experiment
from bee_sim.vector_env import VectorBeeEnv


def latency(cfg, name: str, seed: int, n: int = 500) -> dict:
    """observation -> action for one bee, (1, 1, ...) slices, as the ROS 2 agent calls it.
    Wall time, and the thread's CPU time (the same less the time other processes took the
    core: what a loaded machine adds)."""
    pol = make_policy(name, cfg, seed=0)
    env = VectorBeeEnv(cfg)
    obs = env.reset([seed])
    slices, rng = [], np.random.default_rng(0)
    while len(slices) < n:
        slices += [type(obs)(**{k: (v[:1, i:i + 1] if k != "orphan_ids" else v[:1])
                                for k, v in vars(obs).items()}) for i in range(cfg.env.bees)]
        a, c = make_policy("greedy", cfg).act(obs)
        obs, *_ = env.step(a, c)
        if env.world.t >= env.world.horizon:
            obs = env.reset([int(rng.integers(1 << 30))])
    for s in slices[:20]:
        pol.act(s)
    ts, cpu = [], []
    for s in slices[:n]:
        c0, t0 = time.thread_time(), time.perf_counter()
        pol.act(s)
        ts.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    ts, cpu = np.array(ts) * 1e3, np.array(cpu) * 1e3
    return {"p50_ms": float(np.percentile(ts, 50)), "p99_ms": float(np.percentile(ts, 99)),
            "mean_ms": float(ts.mean()), "cpu_p50_ms": float(np.percentile(cpu, 50)),
            "cpu_p99_ms": float(np.percentile(cpu, 99))}


def quality(cfg, name: str, horizon: int, seeds) -> dict:
    c = cfg.replace(**{"env.horizon": horizon})
    pol = make_policy(name, c, seed=0)
    world = play(World(c, [generate(c, int(s)) for s in seeds]), pol)
    sc = [world.score(i) for i in range(world.B)]
    pollen = np.array([s.pollen for s in sc])
    hd = np.array([100 * s.hard_in_window / max(s.hard_total, 1) for s in sc])
    return {"pollen_mean": float(pollen.mean()), "pollen_std": float(pollen.std()),
            "hd_mean": float(hd.mean()), "hd_std": float(hd.std()),
            "flowers_mean": float(np.mean([s.flowers for s in sc]))}


def training(runs: Path) -> dict:
    out = {}
    for algo in LEARNED:
        log = runs / algo / "log.json"
        if not log.is_file():
            continue
        rows = json.loads(log.read_text())["rows"]
        out[algo] = {"episodes_done": rows[-1]["episodes"], "wall_s": rows[-1]["wall_s"],
                     "agent_steps_per_s_mean": float(np.mean([r["agent_steps_per_s"]
                                                              for r in rows])),
                     "last_eval": {k: rows[-1].get(k) for k in ("eval_pollen", "eval_hd",
                                                                "greedy_pollen", "greedy_hd")}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--horizons", type=int, nargs="+", default=[100, 400, 800])
    ap.add_argument("--policies", nargs="+", default=["ddqn", "pg", "greedy", "random"])
    ap.add_argument("--out", default="out/bench_learners.json")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config()
    study = load_experiment(config_dir() / "experiment.yaml")
    seeds = list(range(study.seed, study.seed + study.scenarios))
    res = {"host": platform.node(), "cpu_threads": torch.get_num_threads(),
           "latency": {p: latency(cfg, p, seeds[0]) for p in args.policies
                       if p in LEARNED},
           "training": training(Path(args.runs)),
           "quality": {str(T): {p: quality(cfg, p, T, seeds) for p in args.policies}
                       for T in args.horizons},
           "held_out_seeds": [seeds[0], seeds[-1]]}
    text = json.dumps(res, indent=1)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
