"""The contention rule for orphans, as a pure function, and the split step that uses it."""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.core import World, generate, play
from bee_sim.core.claims import (
    NO_WINNER,
    adoptions,
    resolve_claims,
    scores_by_slot,
    slot_of,
    winners_by_slot,
)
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


# ------------------------------------------------------------------ orphan slots

def test_the_slot_mapping_turns_flower_ids_into_slots_and_back():
    """Messages name orphans by flower id, the world by slot: one mapping serves the world
    node, the retask node and replay."""
    ids = np.array([4, 9, 12, -1])
    assert slot_of(ids) == {4: 0, 9: 1, 12: 2}
    scores = scores_by_slot(ids, 3, [(0, [9, 77], [0.8, 0.9]), (2, [4], [0.6]),
                                     (5, [4], [1.0]), (1, [12, 4], [0.7])])
    # flower 77 is not listed, bee 5 does not exist, bee 1's ragged claim pairs up once
    assert scores.tolist() == [[0, 0.8, 0, 0], [0, 0, 0.7, 0], [0.6, 0, 0, 0]]
    winners, unlisted = winners_by_slot(ids, [(12, 2), (4, 1), (30, 0)])
    assert winners.tolist() == [1, NO_WINNER, 2, NO_WINNER] and unlisted == [(30, 0)]
    assert adoptions(ids, winners) == [(4, 1), (12, 2)]
    settled = resolve_claims(scores, np.ones(3, bool), ids >= 0, 0.5)
    assert adoptions(ids, settled) == [(4, 2), (9, 0), (12, 1)]


def test_play_is_the_loop_every_caller_shares(tiny_cfg):
    """core.play steps to the horizon and hands each turn to on_step; run_episode is it."""
    seen = []
    policy = make_policy("greedy", tiny_cfg)
    world = World(tiny_cfg, [generate(tiny_cfg, 3)])
    play(world, policy, on_step=lambda w, turn: seen.append((turn.t, w.t, turn.actions.shape)))
    assert [s[:2] for s in seen] == [(t, t + 1) for t in range(tiny_cfg.env.horizon)]
    assert seen[0][2] == (1, tiny_cfg.env.bees)
    assert world.score(0) == run_episode(tiny_cfg, policy, seed=3).score
