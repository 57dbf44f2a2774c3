"""The contention rule for orphans, as a pure function, and the split step that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.core import World, generate
from bee_sim.core.claims import NO_WINNER, resolve_claims
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy


def test_best_score_wins_ties_to_lower_id_threshold_is_strict():
    scores = np.array([[0.9, 0.6, 0.5, np.nan],
                       [0.7, 0.6, 0.4, 0.9],
                       [0.95, 0.2, 0.5, 0.9]])
    active = np.array([True, True, False])
    listed = np.array([True, True, True, True])
    assert resolve_claims(scores, active, listed, 0.5).tolist() == [0, 0, NO_WINNER, 1]


def test_unlisted_slots_have_no_winner_and_batches_broadcast():
    scores = np.ones((2, 3, 2))
    active = np.array([[False, True, True], [True, True, True]])
    listed = np.array([[True, False], [False, True]])
    assert resolve_claims(scores, active, listed, 0.5).tolist() == [[1, -1], [-1, 0]]


def test_settling_claims_elsewhere_gives_the_same_episode(tiny_cfg):
    """begin_step + resolve_claims + end_step(winners) == step(actions, claims)."""
    for seed in range(6):
        policy = make_policy("random", tiny_cfg, seed)
        reference = run_episode(tiny_cfg, policy, seed=seed)
        policy.reset(seed)
        world = World(tiny_cfg, [generate(tiny_cfg, seed)])
        while world.t < world.horizon:
            act, claims = policy.act(world.obs)
            pending = world.begin_step(act)
            winners = resolve_claims(claims, *world.claim_context(),
                                     tiny_cfg.retask.adopt_threshold)
            world.end_step(pending, winners=winners)
        assert world.score() == reference.score


def test_a_winner_that_may_not_adopt_is_refused(tiny_cfg):
    world = World(tiny_cfg, [generate(tiny_cfg, 0)])
    pending = world.begin_step(np.zeros((1, tiny_cfg.env.bees), dtype=int))
    with pytest.raises(ValueError, match="may not adopt"):
        world.end_step(pending, winners=np.full((1, tiny_cfg.env.max_orphans), 2))
