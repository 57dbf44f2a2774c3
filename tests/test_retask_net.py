"""The retasking network: its pair features, that it learns a synthetic adoption rule, and
that its claims follow the world's claim rule."""

from __future__ import annotations

import numpy as np
import torch
from conftest import one_bee_slices

from bee_agents.config import load_learner_config
from bee_retask.features import DIM, SLICES, eligible_features, pair_features
from bee_retask.net import build, claim_scores
from bee_retask.train import counterfactual_labels, fit
from bee_sim.core.features import BeeFeature, FlowerFeature
from bee_sim.vector_env import VectorBeeEnv


def _cfg(*extra):
    return load_learner_config("tiny", ["retask_net.embed_dim=16", *extra])


def _with_orphans(cfg):
    env = VectorBeeEnv(cfg.world)
    obs = env.reset([1, 2, 3, 4])
    while not obs.orphan_mask.any():
        obs, *_ = env.step(np.zeros(obs.bee.shape[:2], np.int64))
    return obs


def test_pair_features():
    cfg = _cfg()
    obs = _with_orphans(cfg)
    f, elig = pair_features(obs, cfg.world, cfg.retask_net)
    B, N, O = obs.orphan_mask.shape
    assert f.shape == (B, N, O, DIM) and elig.shape == (B, N, O)
    assert not elig[obs.bee[..., BeeFeature.TERMINATED] > 0].any()   # failed bees never claim
    assert (elig <= (obs.orphan_mask > 0)).all()
    path = f[..., SLICES["path"]]
    assert ((path[..., 2] > 0) & (path[..., 2] <= 1)).all()    # s_path = exp(-detour / 5)
    reach = obs.orphans[..., FlowerFeature.IN_REACH] > 0
    assert np.allclose(path[..., 2][reach & elig], 1.0)        # in reach now: no detour


def test_one_bees_eligible_features_are_the_batch_ones_bit_for_bit():
    """An agent computes its own pairs' features (eligible_features, one bee); learning and
    the batched env compute everyone's (pair_features). The retasking network must see the
    same float32 values, or its claims would differ between the service and the study."""
    from bee_sim.core import World, generate
    from bee_sim.policies import make_policy
    for extra in ([], ["retask_net.unreachable_detour=3", "retask_net.path_scale=2.5",
                       "retask_net.urgent_above=0.7"]):
        cfg = load_learner_config("default", extra)
        world = World(cfg.world, [generate(cfg.world, s) for s in range(2)])
        greedy, pairs = make_policy("greedy", cfg.world), 0
        while world.t < min(world.horizon, 300):
            if world.obs.orphan_mask.any():
                for one in one_bee_slices(world.obs):
                    feats, eligible = pair_features(one, cfg.world, cfg.retask_net)
                    got_eligible, got = eligible_features(one, cfg.world, cfg.retask_net)
                    assert (got_eligible == eligible).all()
                    assert got.shape == feats[eligible].shape and got.dtype == np.float32
                    assert (got.view(np.int32) == feats[eligible].view(np.int32)).all()
                    pairs += got.shape[0]
            world.step(*greedy.act(world.obs))
        assert pairs > 1000, pairs


def test_learns_a_synthetic_adoption_rule():
    """y = 1 iff the orphan is near the bee's path (s_path > 0.5) and the bee has room
    (remaining capacity > 0.3): the net must learn it from 3,000 examples."""
    cfg = _cfg("retask_net.lr=0.003", "retask_net.l2=0.0")
    rng = np.random.default_rng(0)
    X = rng.random((4000, DIM)).astype(np.float32)
    y = ((X[:, SLICES["path"]][:, 2] > 0.5) & (X[:, SLICES["context"]][:, 3] > 0.3))
    torch.manual_seed(0)
    net = build(cfg.retask_net)
    hist = fit(net, X[:3000], y[:3000].astype(np.float32), cfg.retask_net, epochs=25)
    with torch.no_grad():
        pred = (net.p_adopt(torch.from_numpy(X[3000:])) > 0.5).numpy()
    assert hist[-1] < hist[0]
    assert (pred == y[3000:]).mean() > 0.93


def test_claims_are_probabilities_on_eligible_pairs_only():
    cfg = _cfg()
    obs = _with_orphans(cfg)
    torch.manual_seed(0)
    scores = claim_scores(build(cfg.retask_net).eval(), obs, cfg.world, cfg.retask_net)
    _, elig = pair_features(obs, cfg.world, cfg.retask_net)
    assert scores.shape == obs.orphan_mask.shape
    assert ((scores >= 0) & (scores <= 1)).all() and (scores[~elig] == 0).all()


def test_counterfactual_labels_are_binary():
    cfg = _cfg()
    X, Y = counterfactual_labels(cfg.world, cfg.retask_net, [5, 6])
    assert X.shape[0] == Y.shape[0] > 0 and X.shape[1] == DIM
    assert set(np.unique(Y)) <= {0.0, 1.0}


def test_pairs_out_of_row_reach_get_the_label_playing_them_gives(monkeypatch):
    """Labels skip playing a bee whose row never passes the orphan; playing every pair
    instead must give the same labels."""
    import bee_retask.train as train
    cfg = load_learner_config("default")
    seeds = [900000, 900001, 900002]
    X, Y = counterfactual_labels(cfg.world, cfg.retask_net, seeds)
    played = []
    real = train._play_adoptions
    monkeypatch.setattr(train, "_play_adoptions",
                        lambda *a: played.append(len(a[-1])) or real(*a))
    counterfactual_labels(cfg.world, cfg.retask_net, seeds)
    assert 0 < sum(played) < len(Y)            # some pairs were not played
    monkeypatch.setattr(train, "row_reaches", lambda a, b: np.ones(np.shape(a), bool))
    X_all, Y_all = counterfactual_labels(cfg.world, cfg.retask_net, seeds)
    assert np.array_equal(X, X_all) and np.array_equal(Y, Y_all)
