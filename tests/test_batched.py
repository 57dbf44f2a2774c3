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


def test_a_taken_world_steps_exactly_like_the_rows_it_was_taken_from(tiny_cfg):
    """World.take copies states (a search branches on it): the copies and the originals step
    to the same observations, scores and rewards, and stepping a copy leaves its source."""
    from bee_sim.core import World
    world = World(tiny_cfg, [generate(tiny_cfg, s) for s in (0, 1, 2)])
    rng = np.random.default_rng(5)
    B, N, O = world.B, world.N, world.O
    for _ in range(12):   # into the episode: failures, orphans, adoptions
        world.step(rng.integers(0, world.n_actions, (B, N)), rng.random((B, N, O)))
    rows = [2, 0, 0]
    other = world.take([1])
    energy, load, t = world.energy.copy(), world.load.copy(), world.t
    other.step(rng.integers(0, world.n_actions, (1, N)))   # a copy steps on its own
    assert world.t == t and (world.energy == energy).all() and (world.load == load).all()
    copy = world.take(rows)
    while world.t < world.horizon:
        act = rng.integers(0, world.n_actions, (B, N))
        claims = rng.random((B, N, O))
        ref = world.step(act, claims)
        got = copy.step(act[rows], claims[rows])
        np.testing.assert_array_equal(got.reward, ref.reward[rows])
        for field in ("bee", "tasks", "orphans", "action_mask", "task_ids", "orphan_ids"):
            np.testing.assert_array_equal(getattr(copy.obs, field),
                                          getattr(world.obs, field)[rows], err_msg=field)
    assert [copy.score(k) for k in range(3)] == [world.score(r) for r in rows]
