"""Same seed, same config, same actions: the same trajectory, bit for bit, in process and
across processes."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np

from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy

SCRIPT = """
import hashlib, sys
from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
cfg = load_config(sys.argv[1])
r = run_episode(cfg, make_policy(sys.argv[2], cfg, seed=3), seed=int(sys.argv[3]))
h = hashlib.sha256(r.actions.tobytes() + r.rewards.tobytes() + repr(r.score).encode())
print(h.hexdigest())
"""


def episode_digest(preset: str, policy: str, seed: int) -> str:
    cfg = load_config(preset)
    r = run_episode(cfg, make_policy(policy, cfg, seed=3), seed=seed)
    h = hashlib.sha256(r.actions.tobytes() + r.rewards.tobytes() + repr(r.score).encode())
    return h.hexdigest()


def test_same_seed_gives_the_same_bytes_in_process():
    for policy in ("greedy", "random"):
        assert episode_digest("default", policy, 7) == episode_digest("default", policy, 7)
    assert episode_digest("default", "greedy", 7) != episode_digest("default", "greedy", 8)


def test_same_seed_gives_the_same_bytes_in_another_process():
    here = episode_digest("default", "greedy", 7)
    out = subprocess.run([sys.executable, "-c", SCRIPT, "default", "greedy", "7"],
                         capture_output=True, text=True, check=True,
                         env={"PYTHONHASHSEED": "123", "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == here


def test_replaying_recorded_actions_reproduces_the_episode():
    from bee_sim.core import World
    cfg = load_config("tiny")
    policy = make_policy("greedy", cfg)
    r = run_episode(cfg, policy, seed=4)
    world = World(cfg, [r.scenario])
    for t in range(cfg.env.horizon):
        act, claims = policy.act(world.obs)
        res = world.step(act, claims)
        np.testing.assert_array_equal(np.where(res.acted[0], act[0], 0), r.actions[t])
        np.testing.assert_array_equal(res.reward[0], r.rewards[t])
    assert world.score(0) == r.score
