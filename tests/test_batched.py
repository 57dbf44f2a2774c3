"""The batched environment gives exactly the trajectories of B single environments."""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.core import generate
from bee_sim.env import BeeForagingEnv
from bee_sim.vector_env import VectorBeeEnv


@pytest.mark.parametrize("preset, seeds", [("tiny", [0, 1, 2, 3, 4]), ("default", [7, 8, 9])])
def test_batched_equals_single_on_random_action_streams(preset, seeds):
    vec = VectorBeeEnv(preset)
    cfg = vec.cfg
    obs_b = vec.reset(seeds)
    singles = [BeeForagingEnv(cfg) for _ in seeds]
    for env, seed in zip(singles, seeds, strict=True):
        env.reset(options={"scenario": generate(cfg, seed)})
    rng = np.random.default_rng(123)
    B, N, O = len(seeds), cfg.env.bees, cfg.env.max_orphans
    done = False
    while not done:
        # mostly allowed actions, some garbage, and random claims
        keys = rng.random(obs_b.action_mask.shape)
        actions = np.where(obs_b.action_mask > 0, keys, -1).argmax(-1)
        actions = np.where(rng.random((B, N)) < 0.05, rng.integers(-2, 40, (B, N)), actions)
        claims = rng.random((B, N, O))
        obs_b, rew_b, term_b, done, _ = vec.step(actions, claims)
        for b, env in enumerate(singles):
            live = list(env.agents)
            obs, rew, term, trunc, _ = env.step(
                {a: actions[b, int(a.split("_")[1])] for a in live},
                {a: claims[b, int(a.split("_")[1])] for a in live})
            for a in live:
                i = int(a.split("_")[1])
                assert rew[a] == rew_b[b, i]
                assert term[a] == term_b[b, i]
                for key, value in obs[a].items():
                    np.testing.assert_array_equal(value, getattr(obs_b, key)[b, i], err_msg=key)
            assert trunc.get(live[0], done) == done if live else True
    for b, env in enumerate(singles):
        assert env.score() == vec.scores()[b]
