"""The default learned policy, hdrl (bee_agents/imitation.py): it learns, it never wastes an
action, and its retasking net claims the orphans it should.

These are the tests that would have caught the failures of the first learned policies: a
policy below greedy, harvest attempts that cannot pay, a retasking net that never claims.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import hand_scenario

from bee_agents.config import load_learner_config
from bee_agents.hierarchy import GOAL_NOTHING, GOAL_OFFLOAD, GOAL_RECHARGE, HARVEST_ASSIGNED
from bee_agents.imitation import RolloutTeacher, goal_of
from bee_agents.loop import evaluate
from bee_agents.train import run_training
from bee_sim.config import load_config
from bee_sim.core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, World, generate, play
from bee_sim.policies import make_policy
from bee_sim.vector_env import VectorBeeEnv


def test_each_teacher_action_is_labelled_with_the_goal_it_serves():
    actions = np.array([DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, HARVEST + 7])
    assert goal_of(actions).tolist() == [GOAL_NOTHING, GOAL_OFFLOAD, GOAL_RECHARGE,
                                         HARVEST_ASSIGNED, HARVEST_ASSIGNED]


def test_the_rollout_teacher_plays_better_than_greedy():
    """The teacher hdrl imitates: greedy, each bee's alternatives tried in copies of the world
    for 30 steps. Played itself on held-out default scenarios at T = 100, it stores more
    pollen than greedy (it measured +2.2 % on 10 of them)."""
    world = load_config(None, ["env.horizon=100"])
    cfg = load_learner_config()
    seeds = range(1000000, 1000004)
    taught = World(world, [generate(world, s) for s in seeds])
    teacher = RolloutTeacher(world, cfg.hdrl.lookahead)
    greedy = make_policy("greedy", world)
    while taught.t < taught.horizon:
        taught.step(teacher(taught), greedy.act(taught.obs)[1])
    plain = play(World(world, [generate(world, s) for s in seeds]), greedy)
    pollen = [np.mean([w.score(b).pollen for b in range(w.B)]) for w in (taught, plain)]
    assert pollen[0] > pollen[1], pollen


def test_imitation_on_the_tiny_world_reaches_95_percent_of_greedy(tmp_path):
    """A small hdrl run from scratch (BC, then two DAgger rounds): on held-out scenarios its
    pollen is at least 95 % of greedy's."""
    cfg = load_learner_config("tiny", ["hdrl.rounds=3", "hdrl.rollouts=2",
                                       "hdrl.embed_dim=32", "hdrl.heads=2"],
                              learners="learners_tiny")
    path = run_training("hdrl", cfg, out=tmp_path, quiet=True)
    world = cfg.world
    seeds = range(900000, 900012)
    learned = evaluate(world, make_policy("hdrl", world, checkpoint=str(path)), seeds)
    greedy = evaluate(world, make_policy("greedy", world), seeds)
    assert learned["pollen"] >= 0.95 * greedy["pollen"], (learned, greedy)


@pytest.mark.parametrize("horizon", [100, 400])
def test_the_shipped_hdrl_never_attempts_a_harvest_that_cannot_pay(horizon):
    """Every action it takes is one the rules allow: no harvest out of its window (it would
    cost 10 energy and give nothing), no empty offload; and no bee runs out of energy."""
    world = load_config(None, [f"env.horizon={horizon}"])
    policy = make_policy("hdrl", world, seed=0)
    env = VectorBeeEnv(world)
    obs, done = env.reset(range(1000000, 1000004)), False
    while not done:
        obs, _, _, done, info = env.step(*policy.act(obs))
        assert not info["invalid"].any()
    for s in env.scores():
        assert s.late_harvests == 0 and s.invalid_actions == 0 and s.failures_energy == 0


def test_the_shipped_retasking_net_claims_an_orphan_on_its_way():
    """Bee 0 fails at step 1, leaving a flower that bee 1 passes two steps later, with room
    and time to spare: the retasking net claims it (p_adopt above the threshold) and bee 1
    adopts and harvests it."""
    world = load_config(None)
    horizon = world.env.horizon
    scenario = hand_scenario(
        12, horizon, [(3, 0, 1), (5, 0, None), (9, 0, None)],
        [dict(row=4, col=4, owner=0, pollen=15.0, priority=0.99),
         dict(row=9, col=6, owner=2), dict(row=5, col=9, owner=1)])
    w = World(world, [scenario])
    policy = make_policy("hdrl", world, seed=0)
    claimed = []
    def watch(_, turn):
        if turn.claims is not None:
            claimed.append(float(turn.claims[0, 1].max()))
    play(w, policy, watch)
    assert claimed and max(claimed) > world.retask.adopt_threshold
    s = w.score(0)
    assert s.orphans == 1 and s.orphans_adopted == 1 and s.orphans_harvested == 1
