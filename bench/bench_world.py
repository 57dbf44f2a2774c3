"""World speed against the goals: single env, batched env, and MPE simple_spread as the peer.

    scripts/dev.sh bench bench_world [--steps N] [--quick] [--config FILE] [--set KEY=VALUE ...]

It prints one JSON object:
  single   the PettingZoo env (dict in / dict out), one episode after another (reset when
           `env.agents` is empty):
             step_only      only `env.step` is timed; actions are drawn beforehand from the
                            observation's action mask (uniform over allowed actions, with random
                            claims), outside the timed region; resets are left out of the time
                            and reported apart (count, mean ms);
             with_sampling  the whole user loop is timed: every live agent's action drawn with
                            `env.action_space(agent).sample(obs[agent]["action_mask"])`, random
                            claims, the step, and the resets when an episode ends;
             with_numpy_sampling  the same, every live agent's action drawn at once with
                            numpy from the stacked masks (a vectorised policy's way);
  batched  `VectorBeeEnv` at B = 1, 64, 1,024, over whole horizons (k x T steps, k per B):
             no_resets      lockstep `VectorBeeEnv(cfg)`: only steps inside episodes are timed;
                            the lockstep `reset(seeds)` between episodes is left out of the time
                            and its cost reported (ms per scenario);
             with_resets    `VectorBeeEnv(cfg, auto_reset=True)`: every step is timed, the
                            in-place resets of the rows whose episode ended included. Over a
                            whole number of horizons each row resets the same number of times,
                            so the reset cost is amortised exactly (all rows start together, so
                            their episodes end on the same steps);
           actions drawn from the mask outside the timed region in both;
  reset    mean ms per scenario of `vec.reset(seeds)` at B = 1,024;
  masks    for each `env.action_mask` (rules, pays), the share of the harvests it shows that
           would give no pollen, and that would keep none (a full load), in random play;
  mpe      PettingZoo's MPE `simple_spread_v3` (package mpe2) with N = 10 agents and discrete
           actions, max_cycles = our horizon, random actions from its action spaces, timed the
           same two ways as `single` ({"skipped": "pip install mpe2"} without the package);
  goals, verdict   the goals (single >= 20,000 env-steps/s; batched >= 1,000,000 agent-steps/s
           at B = 1,024), each variant's measured value, its ratio to the goal and whether it is
           met; bee_sim single over MPE for scale.
An agent-step is one bee slot of one env step (env steps x N), as in the batched goal; `single`
also gives the agent-steps of the live bees only. --quick is a smoke run (small counts).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import sys
import time
from typing import Any

import numpy as np

from bee_sim.cliargs import add_config_arguments, config_from_args
from bee_sim.core import HARVEST
from bee_sim.env import BeeForagingEnv
from bee_sim.vector_env import VectorBeeEnv

GOAL_SINGLE_ENV_STEPS = 20_000        # env-steps/s of one env
GOAL_BATCHED_AGENT_STEPS = 1_000_000  # agent-steps/s at B = 1,024
GOAL_BATCH = 1024
MPE_AGENTS = 10
# batch size -> horizons stepped in each batched run (full, quick)
BATCHES = {1: (10, 1), 64: (4, 1), 1024: (2, 1)}


def masked_random(rng: np.random.Generator, mask: np.ndarray) -> np.ndarray:
    """Uniform over the allowed actions along the last axis."""
    return np.where(mask > 0, rng.random(mask.shape), -1.0).argmax(-1)


def warm_up(cfg) -> None:
    """One untimed episode, so each kernel is loaded from numba's cache (or compiled) and
    its first call is not in a timed region."""
    vec, rng = VectorBeeEnv(cfg), np.random.default_rng(0)
    obs, done = vec.reset([0, 1]), False
    while not done:
        obs, _, _, done, _ = vec.step(masked_random(rng, obs.action_mask),
                                      rng.random(obs.orphan_mask.shape))


def _rate(count: float, seconds: float) -> int | None:
    return round(count / seconds) if seconds > 0 else None


# ---------------------------------------------------------------------- single env

def _sample_from_mask(env, obs, rng, O):
    """Each agent's action uniform over its mask (numpy, one agent at a time), and claims."""
    return ({a: int(masked_random(rng, obs[a]["action_mask"])) for a in env.agents},
            {a: rng.random(O) for a in env.agents})


def _sample_with_spaces(env, obs, rng, O):
    """Each agent's action from `env.action_space(a).sample(mask)`, as gymnasium offers."""
    return ({a: env.action_space(a).sample(obs[a]["action_mask"]) for a in env.agents},
            {a: rng.random(O) for a in env.agents})


def _sample_all_at_once(env, obs, rng, O):
    """Every live agent at once from the stacked masks, as a vectorised policy does."""
    agents = env.agents
    masks = np.stack([obs[a]["action_mask"] for a in agents])
    return (dict(zip(agents, masked_random(rng, masks).tolist(), strict=True)),
            dict(zip(agents, rng.random((len(agents), O)), strict=True)))


def bench_single(cfg, steps: int, sample, *, whole_loop: bool, seed: int) -> dict[str, Any]:
    """The PettingZoo env, one episode after another. `whole_loop`: the user's loop is timed
    whole (sampling, step, resets); else only env.step, the resets reported apart."""
    env = BeeForagingEnv(cfg)
    rng = np.random.default_rng(seed)
    O = cfg.env.max_orphans
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    obs, _ = env.reset(seed=0)
    elapsed, reset_s, done, episodes, live = 0.0, 0.0, 0, 0, 0
    t_start = time.perf_counter()
    while done < steps:
        actions, claims = sample(env, obs, rng, O)
        live += len(actions)
        t0 = time.perf_counter()
        obs, *_ = env.step(actions, claims)
        elapsed += time.perf_counter() - t0
        done += 1
        if not env.agents:
            episodes += 1
            t0 = time.perf_counter()
            obs, _ = env.reset(seed=episodes)
            reset_s += time.perf_counter() - t0
    if whole_loop:
        elapsed = time.perf_counter() - t_start
    out = _single_result(cfg, done, live, elapsed, episodes, reset_s, timed_resets=whole_loop)
    if whole_loop:
        out["env_steps_per_s_excluding_resets"] = _rate(done, elapsed - reset_s)
    return out


def _single_result(cfg, steps: int, live: int, elapsed: float, resets: int, reset_s: float,
                   *, timed_resets: bool) -> dict[str, Any]:
    env_rate = _rate(steps, elapsed)
    return {"steps": steps,
            "env_steps_per_s": env_rate,
            "agent_steps_per_s": _rate(steps * cfg.env.bees, elapsed),
            "live_agent_steps_per_s": _rate(live, elapsed),
            "us_per_step": round(1e6 * elapsed / steps, 1),
            "resets": resets,
            "resets_timed": timed_resets,
            "reset_ms_mean": round(1000 * reset_s / resets, 3) if resets else None,
            "ratio_to_goal": round(env_rate / GOAL_SINGLE_ENV_STEPS, 4) if env_rate else None}


# ---------------------------------------------------------------------- batched

def bench_batched_no_resets(cfg, batch: int, steps: int) -> dict[str, Any]:
    """Lockstep episodes; only the steps are timed, the resets between episodes apart."""
    vec = VectorBeeEnv(cfg)
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    obs = vec.reset(seeds=range(batch))
    reset_s, reset_calls = time.perf_counter() - t0, 1
    elapsed, done_steps = 0.0, 0
    while done_steps < steps:
        actions = masked_random(rng, obs.action_mask)
        claims = rng.random(obs.orphan_mask.shape)
        t0 = time.perf_counter()
        obs, _, _, done, _ = vec.step(actions, claims)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if np.any(done) and done_steps < steps:
            t0 = time.perf_counter()
            obs = vec.reset(seeds=range(reset_calls * batch, (reset_calls + 1) * batch))
            reset_s += time.perf_counter() - t0
            reset_calls += 1
    out = _batched_result(cfg, batch, done_steps, elapsed, resets=(reset_calls - 1) * batch)
    out["resets_timed"] = False
    out["reset_ms_per_scenario"] = round(1000 * reset_s / (reset_calls * batch), 4)
    return out


def bench_batched_with_resets(cfg, batch: int, steps: int) -> dict[str, Any]:
    """`auto_reset=True`: every step timed, the in-place resets of ended rows included."""
    vec = VectorBeeEnv(cfg, auto_reset=True)
    rng = np.random.default_rng(0)
    obs = vec.reset(seeds=range(batch))
    elapsed, done_steps, resets, scores_ok = 0.0, 0, 0, True
    while done_steps < steps:
        actions = masked_random(rng, obs.action_mask)
        claims = rng.random(obs.orphan_mask.shape)
        t0 = time.perf_counter()
        obs, _, _, done, info = vec.step(actions, claims)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        ended = int(done.sum())
        resets += ended
        final = info["final_scores"]
        scores_ok &= len(final) == ended and all(bool(done[r]) for r in final)
    out = _batched_result(cfg, batch, done_steps, elapsed, resets=resets)
    out["resets_timed"] = True
    out["final_scores_match_done"] = bool(scores_ok)
    return out


def _batched_result(cfg, batch: int, steps: int, elapsed: float, *, resets: int) -> dict:
    agent_rate = _rate(steps * batch * cfg.env.bees, elapsed)
    return {"batch": batch, "steps": steps,
            "horizons": round(steps / cfg.env.horizon, 3),
            "env_steps_per_s": _rate(steps * batch, elapsed),
            "agent_steps_per_s": agent_rate,
            "ms_per_batched_step": round(1000 * elapsed / steps, 3),
            "resets": resets,
            "ratio_to_goal": round(agent_rate / GOAL_BATCHED_AGENT_STEPS, 4)
            if agent_rate else None}


def bench_reset(cfg, batch: int, repeats: int) -> dict[str, Any]:
    """`vec.reset(seeds)` at `batch`: generating the scenarios and building the world."""
    vec = VectorBeeEnv(cfg)
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        vec.reset(seeds=range(10**6 + r * batch, 10**6 + (r + 1) * batch))
        times.append(time.perf_counter() - t0)
    return {"batch": batch, "repeats": repeats,
            "ms_per_scenario": round(1000 * float(np.mean(times)) / batch, 4),
            "s_per_reset": round(float(np.mean(times)), 3)}


# ---------------------------------------------------------------------- masks

def bench_masks(cfg, episodes: int) -> dict[str, Any]:
    """Of the harvests each `env.action_mask` shows, the share that would give no pollen
    or keep none (a full load), over random play from the mask (docs/rules.md)."""
    out = {}
    for mask in ("rules", "pays"):
        vec = VectorBeeEnv(cfg.replace(**{"env.action_mask": mask}))
        obs = vec.reset(seeds=range(episodes))
        rng = np.random.default_rng(3)
        shown = gives_nothing = keeps_nothing = 0
        done = False
        while not done:
            w = vec.world
            harvests = obs.action_mask[..., HARVEST:] > 0
            shown += int(harvests.sum())
            gives_nothing += int((harvests & ~w._slot_gives).sum())
            keeps_nothing += int((harvests & (w.load >= cfg.bee.capacity)[..., None]).sum())
            obs, _, _, done, _ = vec.step(masked_random(rng, obs.action_mask),
                                          rng.random(obs.orphan_mask.shape))
        out[mask] = {"episodes": episodes, "harvests_shown": shown,
                     "give_no_pollen": round(gives_nothing / shown, 4) if shown else None,
                     "keep_no_pollen": round(keeps_nothing / shown, 4) if shown else None}
    return out


# ---------------------------------------------------------------------- peer: MPE

def _import_mpe():
    """mpe2's simple_spread_v3, or None; pygame's banner kept off stdout (the JSON)."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            from mpe2 import simple_spread_v3
    except ImportError:
        return None
    return simple_spread_v3


def bench_mpe(steps: int, max_cycles: int) -> dict[str, Any]:
    simple_spread_v3 = _import_mpe()
    if simple_spread_v3 is None:
        return {"skipped": "pip install mpe2"}
    from importlib.metadata import version

    def make():
        env = simple_spread_v3.parallel_env(N=MPE_AGENTS, max_cycles=max_cycles,
                                            continuous_actions=False)
        env.reset(seed=0)
        for i, a in enumerate(env.possible_agents):
            env.action_space(a).seed(i)
        return env

    def run(env, timed_sampling: bool) -> dict[str, Any]:
        env.reset(seed=0)
        elapsed, reset_s, done, episodes, live = 0.0, 0.0, 0, 0, 0
        t_start = time.perf_counter()
        while done < steps:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            t0 = time.perf_counter()
            live += len(actions)
            env.step(actions)
            elapsed += time.perf_counter() - t0
            done += 1
            if not env.agents:
                episodes += 1
                t0 = time.perf_counter()
                env.reset(seed=episodes)
                reset_s += time.perf_counter() - t0
        if timed_sampling:
            elapsed = time.perf_counter() - t_start  # the whole loop, resets included
        rate = _rate(done, elapsed)
        return {"steps": done, "env_steps_per_s": rate,
                "agent_steps_per_s": _rate(done * MPE_AGENTS, elapsed),
                "live_agent_steps_per_s": _rate(live, elapsed),
                "us_per_step": round(1e6 * elapsed / done, 1),
                "resets": episodes, "resets_timed": timed_sampling,
                "reset_ms_mean": round(1000 * reset_s / episodes, 3) if episodes else None}

    env = make()
    out = {"package": f"mpe2=={version('mpe2')}", "env": "simple_spread_v3",
           "agents": MPE_AGENTS, "max_cycles": max_cycles, "continuous_actions": False,
           "step_only": run(env, timed_sampling=False),
           "with_sampling": run(env, timed_sampling=True)}
    env.close()
    return out


# ---------------------------------------------------------------------- verdict

def verdict(single: dict, batched: list[dict], mpe: dict) -> list[dict[str, Any]]:
    def entry(goal: str, variant: str, target: int, measured: int | None, unit: str) -> dict:
        return {"goal": goal, "variant": variant, "target": target, "unit": unit,
                "measured": measured,
                "ratio": round(measured / target, 4) if measured else None,
                "met": bool(measured is not None and measured >= target)}

    rows = [entry("single", v, GOAL_SINGLE_ENV_STEPS, single[v]["env_steps_per_s"],
                  "env_steps_per_s")
            for v in ("step_only", "with_sampling", "with_numpy_sampling")]
    at_goal = next((b for b in batched if b["batch"] == GOAL_BATCH), None)
    for v in ("no_resets", "with_resets"):
        r = (at_goal or {}).get(v, {})
        row = entry(f"batched_B{GOAL_BATCH}", v, GOAL_BATCHED_AGENT_STEPS,
                    r.get("agent_steps_per_s"), "agent_steps_per_s")
        rows.append(row)
    for v in ("step_only", "with_sampling"):
        bee, peer = single[v]["env_steps_per_s"], mpe.get(v, {}).get("env_steps_per_s")
        rows.append({"scale": f"bee_sim single / MPE simple_spread N={MPE_AGENTS}",
                     "variant": v, "bee_sim_env_steps_per_s": bee,
                     "mpe_env_steps_per_s": peer,
                     "ratio": round(bee / peer, 3) if bee and peer else None,
                     **({"note": mpe["skipped"]} if "skipped" in mpe else {})})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="single-env (and MPE) steps")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: few steps, one horizon per batched run")
    add_config_arguments(parser, horizon=False, seed=None)
    args = parser.parse_args()
    cfg = config_from_args(args)
    T = cfg.env.horizon
    steps = min(args.steps, 2 * T) if args.quick else args.steps
    t_start = time.perf_counter()
    warm_up(cfg)

    single = {
        "step_only": bench_single(cfg, steps, _sample_from_mask, whole_loop=False, seed=0),
        "with_sampling": bench_single(cfg, steps, _sample_with_spaces, whole_loop=True, seed=1),
        "with_numpy_sampling": bench_single(cfg, steps, _sample_all_at_once, whole_loop=True,
                                            seed=2)}
    batched = []
    for batch, (full, quick) in BATCHES.items():
        n = (quick if args.quick else full) * T
        batched.append({"batch": batch,
                        "no_resets": bench_batched_no_resets(cfg, batch, n),
                        "with_resets": bench_batched_with_resets(cfg, batch, n)})
    reset = bench_reset(cfg, GOAL_BATCH, 1 if args.quick else 2)
    masks = bench_masks(cfg, 8 if args.quick else 64)
    mpe = bench_mpe(steps, max_cycles=T)

    result = {
        "bench": "world",
        "config": cfg.source,
        "quick": args.quick,
        "world": {"bees": cfg.env.bees, "flowers": cfg.env.flowers, "grid": cfg.env.grid,
                  "horizon": T},
        "machine": {"cpus": os.cpu_count(),
                    "cpus_usable": len(os.sched_getaffinity(0))
                    if hasattr(os, "sched_getaffinity") else None,
                    "platform": platform.platform(), "processor": platform.machine(),
                    "python": platform.python_version(), "numpy": np.__version__},
        "goals": {"single_env_steps_per_s": GOAL_SINGLE_ENV_STEPS,
                  f"batched_agent_steps_per_s_at_{GOAL_BATCH}": GOAL_BATCHED_AGENT_STEPS},
        "verdict": verdict(single, batched, mpe),
        "single": single,
        "batched": batched,
        "reset": reset,
        "masks": masks,
        "mpe": mpe,
        "wall_s": round(time.perf_counter() - t_start, 1),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    sys.exit(main())
