"""The PettingZoo Parallel API: PettingZoo's own checkers, then what they do not cover."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import bee_sim
from bee_sim.core import BEE_FEATURES, generate
from bee_sim.env import BeeForagingEnv


def test_parallel_env_is_importable_from_the_package():
    env = bee_sim.parallel_env(config="tiny")
    assert isinstance(env, BeeForagingEnv)
    assert env.possible_agents == ["bee_0", "bee_1", "bee_2", "bee_3"]


@pytest.mark.parametrize("preset", ["tiny", "default"])
def test_pettingzoo_parallel_api_test_passes(preset):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports problems as warnings
        parallel_api_test(bee_sim.parallel_env(config=preset), num_cycles=1000)


def test_pettingzoo_parallel_seed_test_passes():
    parallel_seed_test(lambda: bee_sim.parallel_env(config="tiny"), num_cycles=200)


@pytest.mark.parametrize("energy_max, masked", [(2000, True), (30, True), (30, False)])
def test_observations_lie_in_their_spaces_through_an_episode(tiny_cfg, energy_max, masked):
    """Tight energy and actions the mask forbids included: energy never leaves [0, E_max]."""
    env = bee_sim.parallel_env(config=tiny_cfg.replace(**{"bee.energy_max": energy_max}))
    rng = np.random.default_rng(0)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            for agent, o in obs.items():
                assert env.observation_space(agent).contains(o), (agent, o["bee"])
            actions = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]) if masked
                                         else env.action_space(a).n)) for a in env.agents}
            claims = {a: rng.random(env.cfg.env.max_orphans) for a in env.agents}
            obs, *_ = env.step(actions, claims)


def test_failed_bees_terminate_and_never_come_back(tiny_cfg):
    env = bee_sim.parallel_env(config=tiny_cfg)
    scenario = generate(tiny_cfg, 2)
    failing = {f"bee_{i}": int(s) for i, s in enumerate(scenario.fail_step)
               if 0 <= s < scenario.horizon}
    assert failing, "the tiny preset should schedule failures"
    env.reset(options={"scenario": scenario})
    gone = set()
    t = 0
    while env.agents:
        _, _, term, _, infos = env.step(dict.fromkeys(env.agents, 0))
        t += 1
        for agent, done in term.items():
            if done:
                gone.add(agent)
                assert infos[agent]["cause"] in ("stochastic", "energy")
                if agent in failing:
                    assert t == failing[agent]
        assert not gone & set(env.agents)
    assert set(failing) <= gone
    assert env.score().failures_stochastic == len(failing)


def test_bad_actions_are_counted_not_raised(tiny_cfg):
    env = bee_sim.parallel_env(config=tiny_cfg)
    env.reset(seed=0)
    actions = dict(zip(env.agents, ["harvest", 10**30, -3, 2.5], strict=True))
    _, _, _, _, infos = env.step(actions)
    assert all(infos[a]["invalid"] for a in actions)
    assert env.score().invalid_actions == 4


def test_reset_on_a_given_scenario_and_the_task_ids(tiny_cfg):
    env = bee_sim.parallel_env(config=tiny_cfg)
    scenario = generate(tiny_cfg, 9)
    env.reset(options={"scenario": scenario})
    ids = env.task_ids("bee_1")
    assert sorted(ids[ids >= 0].tolist()) == np.flatnonzero(scenario.owner == 1).tolist()


# ------------------------------------------------------------------ the centralised state

def test_the_state_space_comes_from_the_config_without_a_world(tiny_cfg):
    env = bee_sim.parallel_env(config=tiny_cfg)
    space = env.state_space
    e = tiny_cfg.env
    assert space.shape == (e.bees * len(BEE_FEATURES) + e.flowers * 10,)
    assert space.dtype == np.float32
    assert (space.low == 0).all() and (space.high == 1).all()
    assert env.state_space is space   # one object: seeding it sticks
    with pytest.raises(RuntimeError, match=r"call reset\(\) before state\(\)"):
        env.state()


@pytest.mark.parametrize("preset", ["tiny", "default"])
def test_the_state_lies_in_its_space_and_follows_the_world(preset):
    env = bee_sim.parallel_env(config=preset)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=4)
    assert env.state_space.shape == (env.world.state_size,)
    state = env.state()
    while env.agents:
        assert state.shape == env.state_space.shape
        assert env.state_space.contains(state), (state.min(), state.max(), state.dtype)
        actions = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"])))
                   for a in env.agents}
        obs, *_ = env.step(actions, {a: rng.random(env.cfg.env.max_orphans)
                                     for a in env.agents})
        after = env.state()
        assert not np.array_equal(after, state)   # time moves, at least
        state = after
    assert env.state_space.contains(state)


def test_the_state_is_the_same_for_the_same_seed_and_actions(tiny_cfg):
    envs = [bee_sim.parallel_env(config=tiny_cfg) for _ in range(2)]
    for env in envs:
        env.reset(seed=7)
    rng = np.random.default_rng(2)
    while envs[0].agents:
        np.testing.assert_array_equal(envs[0].state(), envs[1].state())
        actions = {a: int(rng.integers(0, envs[0].action_space(a).n)) for a in envs[0].agents}
        claims = {a: rng.random(tiny_cfg.env.max_orphans) for a in envs[0].agents}
        for env in envs:
            env.step(actions, claims)
    np.testing.assert_array_equal(envs[0].state(), envs[1].state())
    held = envs[0].state()
    envs[0].reset(seed=8)
    assert not np.array_equal(held, envs[0].state())   # a copy: a new episode leaves it
