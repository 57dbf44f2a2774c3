"""The reference policies: legal, local, and greedy clearly better than random."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import numpy as np
import pytest
from conftest import hand_scenario, one_bee_slices

from bee_sim import policies
from bee_sim.config import load_config
from bee_sim.core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, World, generate
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy


@pytest.mark.parametrize("name", ["random", "greedy"])
def test_policies_never_choose_a_disallowed_action(default_cfg, name):
    for seed in range(3):
        r = run_episode(default_cfg, make_policy(name, default_cfg, seed), seed=seed)
        assert r.score.invalid_actions == 0


def test_greedy_beats_random(default_cfg):
    def mean_pollen(name):
        return np.mean([run_episode(default_cfg, make_policy(name, default_cfg, s), seed=s)
                        .score.pollen for s in range(5)])
    assert mean_pollen("greedy") > 1.3 * mean_pollen("random")


def test_greedy_takes_the_earliest_deadline_in_reach(tiny_cfg):
    flowers = [dict(row=2, col=1, owner=0, t_min=0, t_max=30, priority=0.99),
               dict(row=1, col=0, owner=0, t_min=0, t_max=10, priority=0.3),
               dict(row=3, col=0, owner=0, t_min=5, t_max=8, priority=0.99)]  # not yet open
    world = World(tiny_cfg, [hand_scenario(6, 40, [(2, 0, None)], flowers)])
    act, _ = make_policy("greedy", tiny_cfg).act(world.obs)
    assert act[0, 0] == HARVEST + 1


def test_greedy_offloads_before_overflow_and_recharges_when_low(tiny_cfg):
    world = World(tiny_cfg, [hand_scenario(6, 40, [(2, 0, None)], [dict(row=2, col=1, owner=0)])])
    greedy = make_policy("greedy", tiny_cfg)
    world.load[0, 0] = 85.0
    world.obs = world._observe()
    assert greedy.act(world.obs)[0][0, 0] == GROOM_OFFLOAD
    world.energy[0, 0] = 100
    world.obs = world._observe()
    assert greedy.act(world.obs)[0][0, 0] == GROOM_RECHARGE
    world.load[0, 0], world.energy[0, 0] = 0.0, 2000
    world.obs = world._observe()
    assert greedy.act(world.obs)[0][0, 0] == HARVEST + 0
    world.step(*greedy.act(world.obs))
    assert world.harvested[0, 0]
    assert greedy.act(world.obs)[0][0, 0] == DO_NOTHING  # nothing left in reach


@pytest.mark.parametrize("preset", ["default", "all_hard", "failures_together"])
def test_greedy_for_one_bee_decides_what_the_array_form_decides_bit_for_bit(preset):
    """An agent process decides for its one bee (`_act_one`); the batched env, the study and
    the in-process episode decide for many (`_act_array`). Actions and claim scores must be
    the same to the bit, or a distributed episode would not replay its in-process twin.
    Thresholds that float32 does not hold (0.7, 0.3) and no late yield are in the mix."""
    cfg = load_config(preset).replace(**{"greedy.offload_above": 0.7,
                                          "greedy.recharge_below": 0.3,
                                          "flowers.soft_late_yield": 0.0,
                                          "flowers.soft_early_yield": 0.3})
    greedy = make_policy("greedy", cfg)
    world = World(cfg, [generate(cfg, s) for s in range(2)])
    seen = {"claims": 0, "harvest": 0, "groom": 0}
    while world.t < min(world.horizon, 300):
        for one in one_bee_slices(world.obs):
            (a1, c1), (a2, c2) = greedy._act_array(one), greedy._act_one(one)
            assert a2.dtype == a1.dtype and a2.shape == a1.shape and (a2 == a1).all(), (a1, a2)
            assert (c1 is None) == (c2 is None)
            if c1 is not None:
                assert c2.dtype == c1.dtype and c2.shape == c1.shape
                assert (c2.view(np.int64) == c1.view(np.int64)).all(), (c1, c2)
                seen["claims"] += bool(c1.any())
            seen["harvest"] += int(a1[0, 0] >= HARVEST)
            seen["groom"] += int(a1[0, 0] in (GROOM_OFFLOAD, GROOM_RECHARGE))
        world.step(*greedy.act(world.obs))
    assert min(seen.values()) > 0, seen


def test_greedy_claims_orphans_on_its_trajectory_and_the_nearest_wins(tiny_cfg):
    bees = [(1, 0, 1), (2, 5, None), (0, 2, None), (5, 0, None)]
    flowers = [dict(row=1, col=3, owner=0), dict(row=5, col=5, owner=3)]
    world = World(tiny_cfg, [hand_scenario(6, 40, bees, flowers)])
    greedy = make_policy("greedy", tiny_cfg)
    world.step(*greedy.act(world.obs))          # bee 0 fails: flower 0 is an orphan
    _, claims = greedy.act(world.obs)
    assert claims[0, 3, 0] == 0.0               # row 5 never reaches row 1
    assert claims[0, 1, 0] > 0.5 and claims[0, 2, 0] > 0.5
    world.step(*greedy.act(world.obs))
    assert world.owner[0, 0] == 2               # bee 2 passes it sooner


def test_greedy_adopts_and_harvests_orphans_in_full_episodes(default_cfg):
    scores = [run_episode(default_cfg, make_policy("greedy", default_cfg), seed=s).score
              for s in range(5)]
    assert sum(s.orphans_adopted for s in scores) > 0
    assert sum(s.orphans_harvested for s in scores) > 0


def test_policies_see_only_local_observations(default_cfg):
    """A bee's action depends on its own observation slice alone."""
    world = World(default_cfg, [generate(default_cfg, 1)])
    for name in ("greedy",):
        policy = make_policy(name, default_cfg)
        full, _ = policy.act(world.obs)
        for i in range(world.N):
            one = type(world.obs)(**{k: (v[:, i:i + 1] if k != "orphan_ids" else v)
                                     for k, v in world.obs.__dict__.items()})
            assert policy.act(one)[0][0, 0] == full[0, i]


def test_registered_policies_come_from_entry_points(monkeypatch, tiny_cfg):
    """The learned policies register through `bee_sim.policies` entry points; one whose
    package is missing (torch, say) is a one-line error naming what to install."""
    assert {"ddqn", "pg"} <= set(policies.policy_names())
    assert policies.takes_checkpoint("pg") and not policies.takes_checkpoint("greedy")
    ghost = EntryPoint(name="ghost", value="no_such_package_here.policy:make",
                       group=policies.ENTRY_POINT_GROUP)
    monkeypatch.setattr(policies, "_registered", lambda: {"ghost": ghost})
    with pytest.raises(ValueError, match="needs the package 'no_such_package_here'"):
        make_policy("ghost", tiny_cfg)
    with pytest.raises(ValueError, match="--checkpoint applies to the learned policies"):
        make_policy("greedy", tiny_cfg, checkpoint="x.pt")
