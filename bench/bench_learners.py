"""Learners: decision latency of one agent, training throughput (from the run logs),
quality at T = 100, 400, 800 on held-out scenarios for ddqn, pg, greedy and random, and the
learned policy beside greedy (issue 9's goal). Prints one JSON object (and writes it to --out).

    python bench/bench_learners.py [--runs runs] [--horizons 100 400 800]
                                   [--out out/bench_learners.json] [--no-onnx | --onnx-only]
                                   [--versus hdrl] [--versus-horizons 100 200 400 800 1000]

"versus": `--versus` (default hdrl) against greedy in both settings (mixed windows, the
default world, and all-hard), at each of `--versus-horizons`, on the held-out scenarios and on
20 fresh ones after them (never used to choose anything): mean pollen, the ratio, scenarios
won and lost, the two-sided Wilcoxon rank-sum p (the study's test), bees lost to empty
batteries, invalid actions and harvests outside a hard window. `goal_met` is the ratio at or
above 1 at every horizon in both settings, on the held-out scenarios.

Held-out scenarios are the study's (config/experiment.yaml): seed, seed + 1, ... (10 of
them, Table 5's `scenarios`), never used in training or validation. The world is the default
one (config/default.yaml).

"onnx": the learned policies exported to ONNX (bee_agents.onnx_export) and acted without torch
(bee_agents.onnx_policy), beside the torch ones: one bee's decision on the same real slices
(calls alternating, one thread each), agreement, file size, and the memory (VmRSS, VmHWM) of a
fresh process that loads the policy and decides once, as an agent process does.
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


def scores(c, name: str, seeds) -> list:
    """The Score of each seed's scenario, played by `name` in one batched world of `c`."""
    world = play(World(c, [generate(c, int(s)) for s in seeds]), make_policy(name, c, seed=0))
    return [world.score(i) for i in range(world.B)]


def quality(cfg, name: str, horizon: int, seeds) -> dict:
    sc = scores(cfg.replace(**{"env.horizon": horizon}), name, seeds)
    pollen = np.array([s.pollen for s in sc])
    hd = np.array([100 * s.hard_in_window / max(s.hard_total, 1) for s in sc])
    return {"pollen_mean": float(pollen.mean()), "pollen_std": float(pollen.std()),
            "hd_mean": float(hd.mean()), "hd_std": float(hd.std()),
            "flowers_mean": float(np.mean([s.flowers for s in sc]))}


def versus(cfg, name: str, horizons, seed_sets: dict[str, list[int]]) -> dict:
    """`name` beside greedy, per setting, seed set and horizon (see the module's docstring)."""
    from bee_sim.study.stats import ranksum_p
    out: dict = {}
    for setting, over in (("mixed", {}), ("all_hard", {"flowers.hard_fraction": 1.0})):
        for label, seeds in seed_sets.items():
            cells = {}
            for T in horizons:
                c = cfg.replace(**over, **{"env.horizon": T})
                learned, greedy = scores(c, name, seeds), scores(c, "greedy", seeds)
                a = np.array([s.pollen for s in learned])
                g = np.array([s.pollen for s in greedy])
                cells[str(T)] = {
                    f"{name}_pollen": float(a.mean()), "greedy_pollen": float(g.mean()),
                    "ratio": float(a.mean() / g.mean()), "won": int((a > g).sum()),
                    "lost": int((a < g).sum()), "ranksum_p": ranksum_p(a, g),
                    "energy_failures": sum(s.failures_energy for s in learned),
                    "invalid_actions": sum(s.invalid_actions for s in learned),
                    "late_hard_harvests": sum(s.late_harvests for s in learned)}
            out.setdefault(setting, {})[label] = cells
    out["seeds"] = {k: [v[0], v[-1]] for k, v in seed_sets.items()}
    out["goal_met"] = all(c["ratio"] >= 1.0 for st in ("mixed", "all_hard")
                          for c in out[st]["held_out"].values())
    return out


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


# ---------------------------------------------------------------------------- ONNX

RSS_CODE = """
import sys
import numpy as np
from bee_sim.config import load_config
from bee_sim.core.world import Observation
cfg = load_config()
K, O = cfg.env.max_tasks, cfg.env.max_orphans
{load}
z = lambda *shape, dtype=np.float32: np.zeros(shape, dtype)
obs = Observation(bee=np.full((1, 1, 7), 0.5, np.float32), tasks=z(1, 1, K, 9),
                  task_mask=z(1, 1, K, dtype=np.int8), orphans=z(1, 1, O, 9),
                  orphan_mask=np.ones((1, 1, O), np.int8),
                  action_mask=np.ones((1, 1, 3 + K), np.int8),
                  task_ids=np.full((1, 1, K), -1), orphan_ids=z(1, O, dtype=np.int64))
obs.bee[..., 3] = 0   # alive: its orphan pairs are eligible
policy.act(obs)
st = dict(line.split(":", 1) for line in open("/proc/self/status") if ":" in line)
print(int(st["VmRSS"].split()[0]), int(st["VmHWM"].split()[0]), "torch" in sys.modules)
"""


def process_memory(load: str) -> dict:
    """VmRSS and VmHWM (MB) of a fresh Python that runs `load` (binding `policy`) and decides
    once for one bee (orphans listed, so both networks run)."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", RSS_CODE.format(load=load)], capture_output=True,
                         text=True, check=True, timeout=300)
    rss, hwm, has_torch = out.stdout.split()
    return {"rss_mb": int(rss) / 1024, "peak_rss_mb": int(hwm) / 1024,
            "imports_torch": has_torch == "True"}


def one_bee_slices(cfg, seed: int, n: int) -> list:
    """(1, 1, ...) slices of real observations (greedy play), as `latency` collects them."""
    env = VectorBeeEnv(cfg)
    obs = env.reset([seed])
    slices, rng, greedy = [], np.random.default_rng(0), make_policy("greedy", cfg)
    while len(slices) < n:
        slices += [type(obs)(**{k: (v[:1, i:i + 1] if k != "orphan_ids" else v[:1])
                                for k, v in vars(obs).items()}) for i in range(cfg.env.bees)]
        a, c = greedy.act(obs)
        obs, *_ = env.step(a, c)
        if env.world.t >= env.world.horizon:
            obs = env.reset([int(rng.integers(1 << 30))])
    return slices[:n]


def _stats(ts: list[float], cpu: list[float]) -> dict:
    ts, cpu = np.array(ts) * 1e3, np.array(cpu) * 1e3
    return {"p50_ms": float(np.percentile(ts, 50)), "p99_ms": float(np.percentile(ts, 99)),
            "mean_ms": float(ts.mean()), "cpu_p50_ms": float(np.percentile(cpu, 50)),
            "cpu_p99_ms": float(np.percentile(cpu, 99))}


def onnx_bench(cfg, algos, seed: int, n: int = 1000) -> dict:
    """Per algo: latency of the torch policy and of its ONNX export on the same n one-bee
    slices (alternating calls), how many decisions agree, the file sizes, process memory."""
    import tempfile

    from bee_agents.config import default_checkpoint
    from bee_agents.onnx_export import export
    from bee_agents.onnx_policy import make_onnx

    slices = one_bee_slices(cfg, seed, n)
    out = {"slices": n, "threads": 1, "filled_slots_mean": float(np.mean(
        [int((s.task_mask > 0).sum()) for s in slices])),
        "slices_with_orphans": int(sum(bool(s.orphan_mask.any()) for s in slices))}
    with tempfile.TemporaryDirectory() as tmp:
        for algo in algos:
            ck = default_checkpoint(algo)
            path = export(ck, Path(tmp) / f"{algo}.onnx", algo)
            pols = {"torch": make_policy(algo, cfg, seed=0), "onnx": make_onnx(cfg, 0, path, algo)}
            for pol in pols.values():
                for s in slices[:20]:
                    pol.act(s)
            ts = {k: ([], []) for k in pols}
            agree = 0
            for s in slices:
                acts = []
                for k, pol in pols.items():
                    c0, t0 = time.thread_time(), time.perf_counter()
                    a, _ = pol.act(s)
                    ts[k][0].append(time.perf_counter() - t0)
                    ts[k][1].append(time.thread_time() - c0)
                    acts.append(a)
                agree += int(np.array_equal(*acts))
            mem = {"torch": process_memory(f"from bee_agents.policy import make_learned\n"
                                           f"policy = make_learned({algo!r}, cfg)"),
                   "onnx": process_memory(f"from bee_agents.onnx_policy import make_onnx\n"
                                          f"policy = make_onnx(cfg, 0, {str(path)!r}, {algo!r})")}
            out[algo] = {"act": pols["onnx"].record["act"], "agree": agree,
                         "file_mb": {"checkpoint": ck.stat().st_size / 1e6,
                                     "onnx": path.stat().st_size / 1e6},
                         "latency": {k: _stats(*v) for k, v in ts.items()}, "memory": mem}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--horizons", type=int, nargs="+", default=[100, 400, 800])
    ap.add_argument("--policies", nargs="+", default=["ddqn", "pg", "greedy", "random"])
    ap.add_argument("--out", default="out/bench_learners.json")
    ap.add_argument("--no-onnx", action="store_true", help="leave out the ONNX section")
    ap.add_argument("--onnx-only", action="store_true", help="only the ONNX section")
    ap.add_argument("--versus", default="hdrl", help="the learned policy set beside greedy")
    ap.add_argument("--versus-horizons", type=int, nargs="+",
                    default=[100, 200, 400, 800, 1000])
    ap.add_argument("--versus-only", action="store_true", help="only the versus section")
    args = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config()
    study = load_experiment(config_dir() / "experiment.yaml")
    seeds = list(range(study.seed, study.seed + study.scenarios))
    onnx_algos = [p for p in args.policies if p in LEARNED]
    fresh = list(range(seeds[-1] + 1, seeds[-1] + 21))
    if args.versus_only:
        res = {"host": platform.node(), "versus": versus(
            cfg, args.versus, args.versus_horizons, {"held_out": seeds, "fresh": fresh})}
        print(json.dumps(res, indent=1))
        return
    if args.onnx_only:
        res = {"host": platform.node(), "onnx": onnx_bench(cfg, onnx_algos, seeds[0])}
        print(json.dumps(res, indent=1))
        return
    res = {"host": platform.node(), "cpu_threads": torch.get_num_threads(),
           "latency": {p: latency(cfg, p, seeds[0]) for p in args.policies
                       if p in LEARNED},
           "training": training(Path(args.runs)),
           "quality": {str(T): {p: quality(cfg, p, T, seeds) for p in args.policies}
                       for T in args.horizons},
           "held_out_seeds": [seeds[0], seeds[-1]],
           "versus": versus(cfg, args.versus, args.versus_horizons,
                            {"held_out": seeds, "fresh": fresh})}
    if not args.no_onnx:
        res["onnx"] = onnx_bench(cfg, onnx_algos, seeds[0])
    text = json.dumps(res, indent=1)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
