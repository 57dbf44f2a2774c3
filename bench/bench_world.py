"""World speed: single-env steps/s and batched agent-steps/s. Prints one JSON object.

    scripts/dev.sh bench bench_world [--steps N]

Only the environment's step is timed; actions are drawn beforehand from the observation's
action mask (uniform over allowed actions, with random claims), outside the timed region.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from bee_sim.cliargs import add_config_arguments, config_from_args
from bee_sim.env import BeeForagingEnv
from bee_sim.vector_env import VectorBeeEnv


def masked_random(rng, mask):
    return np.where(mask > 0, rng.random(mask.shape), -1.0).argmax(-1)


def bench_single(cfg, steps: int) -> dict:
    """PettingZoo env, dict in / dict out, as a user steps it."""
    env = BeeForagingEnv(cfg)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    done_steps, elapsed, episodes = 0, 0.0, 0
    while done_steps < steps:
        actions = {a: int(masked_random(rng, o["action_mask"])) for a, o in obs.items()}
        claims = {a: rng.random(cfg.env.max_orphans) for a in obs}
        t0 = time.perf_counter()
        obs, *_ = env.step(actions, claims)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if not env.agents:
            episodes += 1
            obs, _ = env.reset(seed=episodes)
    return {"env_steps_per_s": round(done_steps / elapsed), "steps": done_steps,
            "agent_steps_per_s": round(done_steps * cfg.env.bees / elapsed)}


def bench_batched(cfg, batch: int, steps: int) -> dict:
    vec = VectorBeeEnv(cfg)
    rng = np.random.default_rng(0)
    obs = vec.reset(range(batch))
    elapsed, done_steps, resets = 0.0, 0, 0
    while done_steps < steps:
        actions = masked_random(rng, obs.action_mask)
        claims = rng.random(obs.orphan_mask.shape)
        t0 = time.perf_counter()
        obs, _, _, done, _ = vec.step(actions, claims)
        elapsed += time.perf_counter() - t0
        done_steps += 1
        if done:
            resets += 1
            obs = vec.reset(range(resets * batch, (resets + 1) * batch))
    agent_steps = done_steps * batch * cfg.env.bees
    return {"batch": batch, "steps": done_steps,
            "env_steps_per_s": round(done_steps * batch / elapsed),
            "agent_steps_per_s": round(agent_steps / elapsed),
            "ms_per_batched_step": round(1000 * elapsed / done_steps, 3)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2000, help="single-env steps")
    add_config_arguments(parser, horizon=False, seed=None)
    args = parser.parse_args()
    cfg = config_from_args(args)
    result = {
        "bench": "world",
        "config": cfg.source,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__},
        "single": bench_single(cfg, args.steps),
        "batched": [bench_batched(cfg, b, s) for b, s in ((1, 2000), (64, 400), (1024, 100))],
        "goals": {"single_env_steps_per_s": 20000, "batched_agent_steps_per_s_at_1024": 1000000},
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
