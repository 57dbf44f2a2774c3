"""The batched environment gives exactly the trajectories of B single environments."""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.core import BEE_FEATURES, generate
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


def _masked_actions(rng, obs):
    return np.where(obs.action_mask > 0, rng.random(obs.action_mask.shape), -1).argmax(-1)


def _play_single(cfg, scenario, actions, claims):
    """One scenario alone in a World of its own, fed the given per-step actions and claims:
    -> (rewards per step, observations per step, final score)."""
    from bee_sim.core import World
    world = World(cfg, [scenario])
    rewards, observations = [], []
    for a, c in zip(actions, claims, strict=False):
        if world.t >= world.horizon:
            break
        rewards.append(world.step(a[None], c[None]).reward[0])
        observations.append(world.obs)
    return rewards, observations, world.score(0)


def test_mixed_horizons_each_row_ends_at_its_own_and_then_waits(tiny_cfg):
    """Lockstep with rows of three horizons: every row plays exactly its single episode; a
    row past its horizon does nothing (no reward, no action, an unchanged observation)
    until the last row ends, and `done` comes with it."""
    horizons = [6, 15, 10]
    vec = VectorBeeEnv(tiny_cfg)
    obs = vec.reset(seeds=[3, 4, 5], horizons=horizons)
    rng = np.random.default_rng(1)
    B, N, O = 3, tiny_cfg.env.bees, tiny_cfg.env.max_orphans
    log_a, log_c, log_r, log_obs = [], [], [], []
    done, steps = False, 0
    while not done:
        actions, claims = _masked_actions(rng, obs), rng.random((B, N, O))
        before = obs
        obs, reward, _, done, info = vec.step(actions, claims)
        steps += 1
        log_a.append(actions)
        log_c.append(claims)
        log_r.append(reward)
        log_obs.append(obs)
        for b, h in enumerate(horizons):
            if steps > h:   # waiting: nothing happens in this row
                assert not info["acted"][b].any() and (reward[b] == 0).all()
                np.testing.assert_array_equal(obs.tasks[b], before.tasks[b])
        assert done == (steps == max(horizons))
    assert vec.world.steps.tolist() == horizons
    for b, (seed, h) in enumerate(zip([3, 4, 5], horizons, strict=True)):
        scenario = generate(tiny_cfg.replace(**{"env.horizon": h}), seed)
        rewards, observations, score = _play_single(
            tiny_cfg, scenario, [a[b] for a in log_a], [c[b] for c in log_c])
        assert len(rewards) == h
        for t in range(h):
            np.testing.assert_array_equal(rewards[t], log_r[t][b])
            np.testing.assert_array_equal(observations[t].tasks[0], log_obs[t].tasks[b])
        assert score == vec.scores()[b]


def test_auto_reset_starts_each_rows_next_episode_from_the_next_seed(tiny_cfg):
    """With auto_reset every row plays episode after episode without waiting: each is the
    single episode of its seed (seeds count up from the largest given, in row order), its
    final score comes in `info`, and the next episode's first observation is in `obs`."""
    horizons = [5, 8]
    vec = VectorBeeEnv(tiny_cfg, auto_reset=True)
    obs = vec.reset(seeds=[10, 11], horizons=horizons)
    rng = np.random.default_rng(2)
    N, O = tiny_cfg.env.bees, tiny_cfg.env.max_orphans
    episodes = {0: [(10, [], [])], 1: [(11, [], [])]}   # row -> [(seed, actions, claims)]
    finals = {0: [], 1: []}
    next_seed = 12
    for step in range(1, 3 * 8 + 1):
        actions, claims = _masked_actions(rng, obs), rng.random((2, N, O))
        for b in (0, 1):
            episodes[b][-1][1].append(actions[b])
            episodes[b][-1][2].append(claims[b])
        obs, _, _, done, info = vec.step(actions, claims)
        assert done.tolist() == [step % h == 0 for h in horizons]
        assert sorted(info["final_scores"]) == np.flatnonzero(done).tolist()
        for b in np.flatnonzero(done):
            finals[b].append(info["final_scores"][b])
            episodes[b].append((next_seed, [], []))
            first = generate(tiny_cfg.replace(**{"env.horizon": horizons[b]}), next_seed)
            from bee_sim.core import World
            np.testing.assert_array_equal(obs.tasks[b], World(tiny_cfg, [first]).obs.tasks[0])
            next_seed += 1
        assert (vec.world.steps == [step % h for h in horizons]).all()
    for b, h in enumerate(horizons):
        assert len(finals[b]) == 3 * 8 // h
        for (seed, actions, claims), final in zip(episodes[b], finals[b], strict=False):
            scenario = generate(tiny_cfg.replace(**{"env.horizon": h}), seed)
            assert _play_single(tiny_cfg, scenario, actions, claims)[2] == final


def test_state_is_the_whole_world_in_the_unit_box(tiny_cfg):
    from bee_sim.core import World
    world = World(tiny_cfg, [generate(tiny_cfg, s) for s in (0, 1)])
    rng = np.random.default_rng(3)
    first = world.state()
    assert first.shape == (2, world.state_size) and first.dtype == np.float32
    assert world.state_size == tiny_cfg.env.bees * len(BEE_FEATURES) + tiny_cfg.env.flowers * 10
    while world.t < world.horizon:
        world.step(_masked_actions(rng, world.obs), rng.random((2, world.N, world.O)))
        state = world.state()
        assert ((state >= 0) & (state <= 1)).all()
        # each row's state is the state of that scenario alone
        np.testing.assert_array_equal(state[1], world.take([1]).state()[0])
    assert not np.array_equal(state, first)
    orphan = state[:, tiny_cfg.env.bees * len(BEE_FEATURES):].reshape(2, -1, 10)[..., -1]
    np.testing.assert_array_equal(orphan, world.orphan_flags())


@pytest.mark.parametrize("actions, claims, error, match", [
    (None, None, TypeError, "got None"),
    (np.zeros((2, 3), dtype=np.int64), None, ValueError, r"shape \(2, 3\), expected \(2, 4\)"),
    (np.ones((2, 4), dtype=bool), None, TypeError, "bools"),
    (np.zeros((2, 4), dtype=np.int64), np.zeros((2, 4, 3)), ValueError,
     r"claims have shape \(2, 4, 3\), expected \(2, 4, 12\)"),
    (np.zeros((2, 4), dtype=np.int64), np.full((2, 4, 12), "x"), ValueError, "real scores"),
])
def test_the_batched_env_refuses_misuse_before_it_steps(tiny_cfg, actions, claims, error, match):
    """Wrong shapes, bools for actions and claims of the wrong shape are errors at once
    (not when the first orphan appears), and a refused step changes nothing."""
    vec = VectorBeeEnv(tiny_cfg)
    vec.reset([0, 1])
    before = vec.world.take([0, 1])
    with pytest.raises(error, match=match):
        vec.step(actions, claims)
    assert vec.world.t == 0 and vec.scores() == [before.score(0), before.score(1)]
    vec.step(np.zeros((2, 4), dtype=np.int64), np.zeros((2, 4, 12)))   # and it goes on


@pytest.mark.parametrize("make", [
    lambda over: VectorBeeEnv("default", over),
    lambda over: BeeForagingEnv("default", over),
])
def test_both_envs_refuse_a_world_too_big_to_allocate_in_one_line(make):
    """The env constructors read the config through the same bounds: a MemoryError traceback
    before, a one-line ConfigError naming the key now, before anything is allocated."""
    from bee_sim.schema import ConfigError
    with pytest.raises(ConfigError, match=r"env\.max_tasks") as err:
        make(["env.max_tasks=100000"])
    assert "\n" not in str(err.value)
