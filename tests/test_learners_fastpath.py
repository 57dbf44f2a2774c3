"""The acting fast path (worker score blocks, skipped claim features, traced networks) gives
bit-for-bit the actions and claim scores of the plain path: the training-time forward pass
(every worker score) and the untraced retasking network."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import one_bee

from bee_agents import ddqn
from bee_agents.acting import LearnedPolicy, TraceCache
from bee_agents.algos import build_agent
from bee_agents.config import load_learner_config
from bee_agents.encoders import obs_tensors
from bee_agents.hierarchy import HARVEST_ASSIGNED, goal_mask, masked, worker_blocks, worker_mask
from bee_retask.features import pair_features
from bee_retask.net import build as build_retask
from bee_retask.net import claim_scores
from bee_sim.core import HARVEST
from bee_sim.vector_env import VectorBeeEnv

SMALL = ["ddqn.embed_dim=16", "ddqn.heads=2", "pg.embed_dim=16", "pg.heads=2",
         "retask_net.embed_dim=8", "retask_net.heads=2"]


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """As make_ddqn and make_pg run the policies (several threads only wait on each other here)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _random_agent(algo, cfg, seed):
    torch.manual_seed(seed)
    agent = build_agent(algo, cfg).eval()
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():   # spread-out values, so that every goal gets chosen
        for p in agent.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.2)
    return agent, build_retask(cfg.retask_net).eval()


def _reference(agent, retask, obs, cfg):
    """The plain path: every worker score, as training computes them."""
    o = obs_tensors(obs)
    with torch.no_grad():
        e = agent.encoder(o)
        g_val = agent.goal_q(e, o) if isinstance(agent, ddqn.DDQNAgent) else agent.goal_head(e.z)
        goals = masked(g_val, goal_mask(o, agent.resource_mask)).argmax(-1)
        actions = masked(agent.worker(e, o, goals), worker_mask(o, goals)).argmax(-1)
    return goals, actions.numpy().reshape(obs.bee.shape[:2]), _reference_claims(retask, obs, cfg)


def _reference_claims(retask, obs, cfg):
    """The plain claim scores: all pair features, p_adopt of the eligible ones."""
    if not obs.orphan_mask.any():
        return None
    feats, elig = pair_features(obs, cfg.world, cfg.retask_net)
    claims = np.zeros(elig.shape)
    with torch.no_grad():
        claims[elig] = retask.p_adopt(torch.from_numpy(feats[elig])).double().numpy()
    return claims


def _observations(cfg, seeds):
    """Batched observations of random play (failures make orphans), and per-bee slices."""
    env = VectorBeeEnv(cfg.world)
    obs, rng, done = env.reset(seeds), np.random.default_rng(0), False
    while not done:
        yield obs
        mask = obs.action_mask > 0
        a = (rng.random(mask.shape) * mask).argmax(-1)   # uniform among the allowed
        obs, _, _, done, _ = env.step(a)



def _same(got, want):
    (a1, c1), (a2, c2) = got, want
    return (np.array_equal(a1, a2) and (c1 is None) == (c2 is None)
            and (c1 is None or (c1.dtype == c2.dtype and np.array_equal(c1, c2))))


@pytest.mark.parametrize("algo,dims", [("ddqn", SMALL), ("pg", SMALL), ("ddqn", [])])
def test_fast_acting_gives_the_plain_actions_and_claims(algo, dims):
    # the argmax path (a PG samples by default: pg.act)
    cfg = load_learner_config("tiny", [*dims, "failures.fraction=0.75", "env.horizon=20",
                                       "pg.act=mode"])
    agent, retask = _random_agent(algo, cfg, 7)
    eager = LearnedPolicy(cfg, algo, agent, retask)
    fast = LearnedPolicy(cfg, algo, agent, retask, traced=True)
    # the one-bee calls really run traced (an eager fallback would pass vacuously)
    cache = fast.greedy.cache
    assert len(cache.traces) == 4 and all(t is not None for _, t in cache.traces.values())
    assert len(cache.checked) == 3 + cfg.world.env.max_orphans and all(cache.checked.values())
    goals_seen, claimed = set(), 0
    for obs in _observations(cfg, [21, 22]):
        goals, *want = _reference(agent, retask, obs, cfg)
        goals_seen |= set(goals.tolist())
        assert _same(eager.act(obs), want)   # batched: blocks and claim skipping, untraced
        for b in range(obs.bee.shape[0]):
            for i in range(obs.bee.shape[1]):
                one = one_bee(obs, b, i)
                ref = _reference(agent, retask, one, cfg)[1:]
                assert _same(fast.act(one), ref) and _same(eager.act(one), ref)
                claimed += ref[1] is not None and bool(ref[1].any())
    assert HARVEST_ASSIGNED in goals_seen and len(goals_seen) >= 2   # both worker stages ran
    assert claimed > 0, "no slice had a claimable orphan"


def test_worker_blocks_are_the_full_scores():
    cfg = load_learner_config("tiny", SMALL)
    agent, _ = _random_agent("ddqn", cfg, 3)
    obs = next(o for k, o in enumerate(_observations(cfg, [5, 6, 7])) if k == 10)
    o = obs_tensors(obs)
    with torch.no_grad():
        e, goals = agent.greedy_goals(o)
        for goal in range(4):   # the same goal in every row: one block is left out
            g = torch.full_like(goals, goal)
            full, (harvest, fixed) = agent.worker(e, o, g), worker_blocks(g)
            part = agent.worker(e, o, g, (harvest, fixed))
            assert harvest != fixed
            done = slice(HARVEST, None) if harvest else slice(0, HARVEST)
            left = slice(0, HARVEST) if harvest else slice(HARVEST, None)
            assert torch.equal(part[:, done], full[:, done])
            assert torch.isneginf(part[:, left]).all()
            assert not worker_mask(o, g)[:, left].any()   # the mask never allows those


def test_claim_scores_skip_only_what_is_not_claimable():
    cfg = load_learner_config("tiny", [*SMALL, "failures.fraction=0.75"])
    _, retask = _random_agent("pg", cfg, 1)
    for obs in _observations(cfg, [8]):
        got = claim_scores(retask, obs, cfg.world, cfg.retask_net)
        want = _reference_claims(retask, obs, cfg)
        assert (got is None) == (want is None) and (got is None or np.array_equal(got, want))


def test_a_trace_is_used_only_where_it_reproduces_eager_mode():
    class Untraceable(torch.nn.Module):
        def forward(self, x):
            return {"not": "a tensor"}

    class ShapeBranch(torch.nn.Module):   # the trace of one shape is wrong for the other
        def forward(self, x):
            return x * 2 if x.shape[0] == 1 else x * 3

    cache, one, two = TraceCache(), torch.ones(1), torch.ones(2)
    assert cache("u", one.shape, Untraceable, (one,)) == {"not": "a tensor"}
    assert cache.traces["u"][1] is None and cache("u", one.shape, Untraceable, (one,))
    for x, want in ((one, one * 2), (two, two * 3), (one, one * 2), (two, two * 3)):
        assert torch.equal(cache("b", x.shape, ShapeBranch, (x,)), want)
    assert cache.checked[("b", one.shape)] and not cache.checked[("b", two.shape)]
