"""The env's API fails loudly: misuse raises a message that names what to fix, before the
world moves; a policy's bad action (out of range, not a whole number) is counted instead."""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping

import numpy as np
import pytest

import bee_sim
from bee_sim.config import load_config
from bee_sim.core import World, generate
from bee_sim.env import BeeForagingEnv


@pytest.fixture
def env(tiny_cfg) -> BeeForagingEnv:
    env = bee_sim.parallel_env(config=tiny_cfg)
    env.reset(seed=0)
    return env


def noop(env: BeeForagingEnv) -> dict[str, int]:
    return dict.fromkeys(env.agents, 0)


def with_a_failed_bee(tiny_cfg) -> tuple[BeeForagingEnv, str, int]:
    """An env stepped until a bee has failed: (env, that agent, the step it failed at)."""
    env = bee_sim.parallel_env(config=tiny_cfg)
    env.reset(options={"scenario": generate(tiny_cfg, 2)})
    t = 0
    while env.agents:
        _, _, term, _, _ = env.step(noop(env))
        t += 1
        gone = [a for a, done in term.items() if done]
        if gone and env.agents:
            return env, gone[0], t
    raise AssertionError("scenario 2 of the tiny preset should fail a bee mid-episode")


def snapshot(env: BeeForagingEnv) -> tuple:
    w = env.world
    return (w.t, env.score(), list(env.agents), w.energy.copy(), w.bee_col.copy(),
            w.load.copy(), w.alive.copy(),
            {f: getattr(w.obs, f).copy() for f in w.obs.__dataclass_fields__})


def assert_same(before: tuple, after: tuple) -> None:
    assert before[:3] == after[:3]
    for x, y in zip(before[3:7], after[3:7], strict=True):
        np.testing.assert_array_equal(x, y)
    for key, value in before[7].items():
        np.testing.assert_array_equal(value, after[7][key], err_msg=key)


# ------------------------------------------------------------------ actions

def test_step_before_reset_says_call_reset(tiny_cfg):
    with pytest.raises(RuntimeError, match=re.escape("call reset() before step()")):
        BeeForagingEnv(tiny_cfg).step({})


@pytest.mark.parametrize("actions", [None, [0, 0, 0, 0], np.zeros(4, np.int64), 0, "bee_0"])
def test_actions_that_are_not_a_dict_are_a_type_error(env, actions):
    with pytest.raises(TypeError, match=r"actions must be a dict \{agent: action\}"):
        env.step(actions)


def test_an_unknown_agent_is_named_with_the_possible_agents(env):
    with pytest.raises(ValueError, match=r"unknown agent\(s\) 'bee_7'.*bee_0 \.\. bee_3"):
        env.step({**noop(env), "bee_7": 0})
    with pytest.raises(ValueError, match=r"unknown agent\(s\) 0\b"):
        env.step({**noop(env), 0: 0})


def test_an_agent_that_failed_is_named_with_the_step_it_failed_at(tiny_cfg):
    env, gone, t = with_a_failed_bee(tiny_cfg)
    message = rf"actions: {gone} is not live \(it failed at step {t}, stochastic\)"
    with pytest.raises(ValueError, match=message):
        env.step({**noop(env), gone: 0})


def test_a_missing_live_agent_is_named(env):
    actions = noop(env)
    del actions["bee_1"], actions["bee_3"]
    with pytest.raises(ValueError, match=r"no action for live agent\(s\) bee_1, bee_3"):
        env.step(actions)
    with pytest.raises(ValueError, match=r"bee_0, bee_1, bee_2, bee_3"):
        env.step({})


@pytest.mark.parametrize("flag", [True, False, np.True_, np.bool_(False), np.array(True)])
def test_a_bool_action_is_a_type_error_naming_the_agent(env, flag):
    n = env.action_space("bee_2").n
    message = rf"bee_2: action {bool(flag)} is a bool; actions are ints 0\.\.{n - 1}"
    with pytest.raises(TypeError, match=message):
        env.step({**noop(env), "bee_2": flag})


def test_a_step_after_the_episode_says_call_reset(env):
    while env.agents:
        env.step(noop(env))
    for actions in ({}, {"bee_0": 0}):
        with pytest.raises(RuntimeError, match=re.escape("the episode is over: call reset()")):
            env.step(actions)
    env.reset(seed=1)
    env.step(noop(env))   # a reset episode steps again


def test_whole_numbers_of_any_int_or_float_type_are_actions(env):
    """The fast path (ints) and the slow one (numpy scalars, whole floats, 0-d arrays) agree."""
    forms = [lambda a: a, np.int64, np.int8, np.uint16, float, np.float32,
             np.array, lambda a: np.array(a, np.int32)]
    results = []
    for form in forms:
        env.reset(seed=3)
        steps = []
        while env.agents:
            obs = env.step({a: form(2) for a in env.agents})
            steps.append((obs[1], env.score()))
        results.append(steps)
    assert all(r == results[0] for r in results[1:])
    assert results[0][-1][1].invalid_actions == 0   # a recharge is always allowed


def test_bad_actions_of_every_kind_are_counted_not_raised(env):
    bad = ["harvest", 10**30, -3, 2.5, float("nan"), float("inf"), np.uint64(2**63 + 1),
           np.array([1]), None, 1e300, -(10**30)]
    for value in bad:
        env.reset(seed=0)
        actions = {**noop(env), "bee_1": value}
        _, _, _, _, infos = env.step(actions)
        assert infos["bee_1"]["invalid"], value
        assert env.score().invalid_actions == 1, value


# ------------------------------------------------------------------ claims

@pytest.mark.parametrize("claims", [[0.5] * 12, np.zeros((4, 12)), 0.9, "bee_0"])
def test_claims_that_are_not_a_dict_are_a_type_error(env, claims):
    with pytest.raises(TypeError, match=r"claims must be None or a dict \{agent: scores of "
                                        r"shape \(12,\)\}"):
        env.step(noop(env), claims)


def test_claims_of_an_unknown_or_failed_agent_are_named(tiny_cfg):
    env, gone, t = with_a_failed_bee(tiny_cfg)
    with pytest.raises(ValueError, match=r"claims: unknown agent\(s\) 'bee_12'"):
        env.step(noop(env), {"bee_12": np.zeros(12)})
    with pytest.raises(ValueError, match=rf"claims: {gone} is not live \(it failed at step {t}"):
        env.step(noop(env), {gone: np.zeros(12)})


@pytest.mark.parametrize("scores", [
    np.zeros(11), np.zeros(13), np.zeros(1), np.float64(0.7), 0.7, np.zeros((1, 12)),
    np.zeros((12, 1)), [0.1] * 11, [[0.1] * 12], [0.1, [0.2, 0.3]] + [0.0] * 10,
    ["a"] * 12, np.zeros(12, complex), np.zeros(12, bool), np.array([0.1] * 11 + [None]),
    None, {"slot": 0.3},
])
@pytest.mark.parametrize("who", ["all", "one"])
def test_claims_of_the_wrong_shape_or_kind_name_the_agent_and_the_shape(env, scores, who):
    rng = np.random.default_rng(0)
    claims = {a: rng.random(12) for a in env.agents} if who == "all" else {}
    claims["bee_2"] = scores
    with pytest.raises(ValueError, match=r"claims\['bee_2'\]: expected an array-like of "
                                         r"shape \(12,\)"):
        env.step(noop(env), claims)


@pytest.mark.parametrize("bad", [np.inf, -np.inf])
@pytest.mark.parametrize("who", ["all", "one"])
def test_infinite_claims_name_the_agent(env, bad, who):
    claims = {a: np.full(12, 0.2) for a in env.agents} if who == "all" else {}
    claims["bee_3"] = np.array([0.1] * 11 + [bad])
    with pytest.raises(ValueError, match=r"claims\['bee_3'\]: scores must be finite or NaN"):
        env.step(noop(env), claims)


def test_nan_lists_ints_and_a_subset_of_agents_are_claims(env):
    """NaN claims nothing, as a score of 0 does; so does an agent left out of the dict."""
    env.reset(seed=0)
    for claims in ({a: np.full(12, np.nan) for a in env.agents}, {"bee_0": [0.3] * 12},
                   {"bee_1": np.zeros(12, np.int64), "bee_2": np.full(12, np.nan)}, {}, None):
        env.step(noop(env), claims)


# ------------------------------------------------------------------ a refusal changes nothing

def refusals(env: BeeForagingEnv, gone: str) -> list[tuple[dict, object, type]]:
    ok = noop(env)
    first = env.agents[0]
    return [
        (None, None, TypeError),
        ({**ok, "bee_99": 0}, None, ValueError),
        ({**ok, gone: 0}, None, ValueError),
        (dict.fromkeys(env.agents[1:], 0), None, ValueError),
        ({**ok, first: True}, None, TypeError),
        (ok, [0.9] * 12, TypeError),
        (ok, {gone: np.ones(12)}, ValueError),
        (ok, {"bee_99": np.ones(12)}, ValueError),
        (ok, {first: np.ones(11)}, ValueError),
        (ok, {a: np.ones(12) for a in env.agents} | {first: np.full(12, np.inf)}, ValueError),
        # the last agent's action is the bad one: nothing before it may have been applied
        ({**ok, env.agents[-1]: np.bool_(True)}, {a: np.ones(12) for a in env.agents},
         TypeError),
    ]


def test_a_refused_step_leaves_the_world_unchanged(tiny_cfg):
    env, gone, _ = with_a_failed_bee(tiny_cfg)
    for actions, claims, error in refusals(env, gone):
        before = snapshot(env)
        with pytest.raises(error):
            env.step(actions, claims)
        assert_same(before, snapshot(env))
    t = env.world.t
    env.step(noop(env))   # and the next proper step is the next step
    assert env.world.t == t + 1


# ------------------------------------------------------------------ behaviour of a step

def test_the_env_steps_exactly_as_the_world_does_on_the_same_arrays(tiny_cfg):
    """Dict in, dicts out, over the world's arrays: rewards, terminations, infos and
    observations are the world's, claims for a subset of agents included."""
    rng = np.random.default_rng(4)
    for seed in (1, 2, 5):
        scenario = generate(tiny_cfg, seed)
        env, world = BeeForagingEnv(tiny_cfg), World(tiny_cfg, [scenario])
        obs, _ = env.reset(options={"scenario": scenario})
        N, O = world.N, world.O
        while env.agents:
            act = rng.integers(-1, world.n_actions + 1, (1, N))
            claims = rng.random((1, N, O))
            claims[0, rng.random(N) < 0.3] = 0.0   # these do not claim
            live = list(env.agents)
            idx = [env.possible_agents.index(a) for a in live]
            claim_dict = {a: claims[0, i] for a, i in zip(live, idx, strict=True)
                          if claims[0, i].any()}
            obs, rew, term, trunc, infos = env.step(
                {a: int(act[0, i]) for a, i in zip(live, idx, strict=True)}, claim_dict)
            act[0, ~world.alive[0]] = 0
            res = world.step(act, claims)
            assert list(obs) == list(rew) == list(term) == list(trunc) == list(infos) == live
            for a, i in zip(live, idx, strict=True):
                assert rew[a] == res.reward[0, i]
                assert term[a] == res.failed[0, i]
                assert trunc[a] == (res.done and not res.failed[0, i])
                assert infos[a]["invalid"] == res.invalid[0, i]
                assert infos[a]["adopted"] == res.adopted[0, i]
                assert ("cause" in infos[a]) == term[a]
                for key, value in obs[a].items():
                    np.testing.assert_array_equal(value, getattr(world.obs, key)[0, i])
        assert env.score() == world.score(0)


def test_observations_are_not_written_by_later_steps(env):
    """What a step returned stays as it was (a replay buffer keeps it)."""
    kept = []
    obs, _ = env.reset(seed=2)
    while env.agents:
        kept.append((obs, copy.deepcopy(obs)))
        obs, *_ = env.step(noop(env), {a: np.full(12, 0.9) for a in env.agents})
    for returned, copied in kept:
        for agent, o in returned.items():
            for key, value in o.items():
                np.testing.assert_array_equal(value, copied[agent][key], err_msg=key)


class Frozen(Mapping):
    """A Mapping that is not a dict: the API takes any."""

    def __init__(self, d: dict):
        self._d = dict(d)

    def __getitem__(self, key):
        return self._d[key]

    def __iter__(self):
        return iter(self._d)

    def __len__(self):
        return len(self._d)


def test_any_mapping_is_a_dict_of_actions_or_claims(env):
    env.reset(seed=0)
    env.step(Frozen(noop(env)), Frozen({a: np.full(12, 0.9) for a in env.agents}))
    with pytest.raises(ValueError, match=r"no action for live agent\(s\) bee_0"):
        env.step(Frozen({a: 0 for a in env.agents if a != "bee_0"}))
    with pytest.raises(ValueError, match=r"claims\['bee_1'\]: expected"):
        env.step(Frozen(noop(env)), Frozen({"bee_1": np.zeros(3)}))


def test_a_scenario_of_another_size_is_refused_at_reset(tiny_cfg):
    env = BeeForagingEnv(tiny_cfg)
    with pytest.raises(ValueError, match=r"has 10 bees, this env 4 \(env.bees\)"):
        env.reset(options={"scenario": generate(load_config("default"), 0)})


def test_pettingzoos_aec_conversion_steps_the_strict_api(tiny_cfg):
    from pettingzoo.test import api_test
    from pettingzoo.utils.conversions import parallel_to_aec
    api_test(parallel_to_aec(bee_sim.parallel_env(config=tiny_cfg)), num_cycles=100)
