"""Each rule of the world, checked on hand-built scenarios with exact numbers (docs/rules.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import hand_scenario

from bee_sim.core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, World, in_reach
from bee_sim.core.features import BeeFeature
from bee_sim.core.reach import steps_until_reach

E_MAX = 2000


def one_bee_world(cfg, flower: dict | None = None, *, grid=5, horizon=10, bee=(2, 0, None),
                  extra_flowers=()):
    flowers = [{**dict(row=2, col=1, owner=0, pollen=12.0, priority=0.6), **(flower or {})}]
    flowers += list(extra_flowers)
    return World(cfg, [hand_scenario(grid, horizon, [bee], flowers)])


def step1(world, action, claims=None):
    return world.step(np.array([[action]]), claims)


# ---------------------------------------------------------------- the observed time

@pytest.mark.parametrize("scale", [1000, 4])
def test_bees_observe_the_steps_remaining_up_to_the_scale(tiny_cfg, scale):
    """t / T says what share of the episode is left; STEPS_LEFT says how many steps, capped
    at env.steps_left_scale, in every scenario of a batch with mixed horizons."""
    cfg = tiny_cfg.replace(**{"env.steps_left_scale": scale})
    world = World(cfg, [hand_scenario(5, T, [(2, 0, None)], [dict(row=2, col=1, owner=0)])
                        for T in (6, 10)])
    for t in range(6):
        got = world.obs.bee[:, 0, BeeFeature.STEPS_LEFT]
        want = [min(T - t, scale) / scale for T in (6, 10)]
        np.testing.assert_array_equal(got, np.float32(want), err_msg=f"t={t}")
        np.testing.assert_array_equal(world.obs.bee[:, 0, BeeFeature.TIME],
                                      np.float32([t / 6, t / 10]))
        world.step(np.zeros((2, 1), np.int64), None)


# ---------------------------------------------------------------- movement and reach

def test_bees_advance_one_column_per_step_and_wrap_on_their_row(tiny_cfg):
    world = World(tiny_cfg, [hand_scenario(4, 8, [(1, 2, None)], [dict(row=3, col=0, owner=0)])])
    cols = [int(world.bee_col[0, 0])]
    for _ in range(5):
        step1(world, DO_NOTHING)
        cols.append(int(world.bee_col[0, 0]))
        assert world.bee_row[0, 0] == 1
    assert cols == [2, 3, 0, 1, 2, 3]


@pytest.mark.parametrize("flower, expected", [
    ((2, 2), True),    # own cell
    ((1, 2), True),    # above
    ((3, 2), True),    # below
    ((2, 3), True),    # just ahead
    ((2, 1), True),    # just behind
    ((1, 3), False),   # diagonal is distance 2
    ((2, 4), False),   # two ahead
    ((0, 2), False),   # two rows away
])
def test_reach_is_manhattan_distance_one(flower, expected):
    assert bool(in_reach(2, 2, flower[0], flower[1], 6)) is expected


def test_reach_wraps_columns_but_not_rows():
    assert in_reach(2, 5, 2, 0, 6)          # last column reaches the first
    assert in_reach(2, 0, 2, 5, 6)          # and the first the last
    assert not in_reach(0, 3, 5, 3, 6)      # the top row does not touch the bottom one



@pytest.mark.parametrize("grid", [1, 2, 3, 4, 6, 12, 40])
def test_steps_until_reach_is_the_first_column_in_reach_ahead(grid):
    rows = np.arange(min(grid, 5))
    br, bc, fr, fc = np.meshgrid(rows, np.arange(grid), rows, np.arange(grid), indexing="ij")
    expected = np.full(br.shape, -1)
    for ahead in range(grid - 1, -1, -1):   # step column by column; the nearest wins
        expected = np.where(in_reach(br, (bc + ahead) % grid, fr, fc, grid), ahead, expected)
    assert np.array_equal(steps_until_reach(br, bc, fr, fc, grid), expected)

# ---------------------------------------------------------------- harvest and windows

def test_harvest_in_window_gives_full_pollen_and_costs_ten(tiny_cfg):
    world = one_bee_world(tiny_cfg)
    res = step1(world, HARVEST + 0)
    assert world.harvested[0, 0]
    assert world.load[0, 0] == 12.0
    assert world.energy[0, 0] == E_MAX - 10
    # decay 1 x harvest 10, plus phi = R_none (alone, no alternatives) x rho 0.6
    assert res.reward[0, 0] == pytest.approx(10 + 15 * 0.6)
    assert world.score().pollen == 12.0 and world.score().flowers == 1


def test_hard_flower_outside_window_gives_nothing_so_it_cannot_be_harvested(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=True, t_min=5, t_max=9))
    assert world.obs.action_mask[0, 0, HARVEST] == 0   # in reach, but nothing to harvest
    res = step1(world, HARVEST + 0)
    assert not world.harvested[0, 0]
    assert world.load[0, 0] == 0.0
    assert world.energy[0, 0] == E_MAX - 1             # done as DO_NOTHING
    assert res.reward[0, 0] == 0.0 and res.invalid[0, 0]
    assert world.score().late_harvests == 1 and world.score().invalid_actions == 1


def test_soft_flower_before_its_window_has_not_bloomed(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=False, t_min=5, t_max=9))
    assert world.obs.action_mask[0, 0, HARVEST] == 0
    res = step1(world, HARVEST + 0)
    assert not world.harvested[0, 0] and res.invalid[0, 0]
    assert world.load[0, 0] == 0.0 and res.reward[0, 0] == 0.0
    assert world.score().late_harvests == 1


def test_soft_early_yield_is_a_config_value(tiny_cfg):
    cfg = tiny_cfg.replace(**{"flowers.soft_early_yield": 0.5})
    world = one_bee_world(cfg, dict(hard=False, t_min=5, t_max=9))
    res = step1(world, HARVEST + 0)
    assert world.harvested[0, 0]
    assert world.load[0, 0] == 6.0
    assert res.reward[0, 0] == pytest.approx(10 * 0.5 + 15 * 0.6)


def test_soft_flower_after_its_window_gives_the_late_share(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=False, col=0, t_min=0, t_max=2), bee=(2, 0, None))
    for _ in range(5):  # the bee laps the 5-column row: back on the flower at t = 5
        step1(world, DO_NOTHING)
    res = step1(world, HARVEST + 0)
    assert world.harvested[0, 0]
    assert world.load[0, 0] == 6.0
    assert res.reward[0, 0] == pytest.approx((10 - 5) / 10 * 10 * 0.5 + 15 * 0.6)


def test_hard_deadline_bonus_and_time_decay(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=True, col=0, t_min=0, t_max=9), bee=(2, 0, None))
    for _ in range(5):  # the bee laps the 5-column row: back on the flower at t = 5
        step1(world, DO_NOTHING)
    assert world.t == 5 and world.bee_col[0, 0] == 0
    res = step1(world, HARVEST + 0)
    decay = (10 - 5) / 10
    assert res.reward[0, 0] == pytest.approx(decay * (10 + 20) + 15 * 0.6)
    assert world.score().hard_in_window == 1 and world.score().hd_percent == 100.0


def test_overflow_is_lost_and_penalised(tiny_cfg):
    world = one_bee_world(tiny_cfg)
    world.load[0, 0] = 95.0
    res = step1(world, HARVEST + 0)
    assert world.load[0, 0] == 100.0
    assert world.score().pollen == 5.0 and world.score().pollen_lost == 7.0
    kept = 5 / 12   # the harvest terms pay only for the pollen that fits in the load
    assert res.reward[0, 0] == pytest.approx((10 + 15 * 0.6) * kept - 10)


def test_a_harvest_into_a_full_load_earns_only_the_penalty(tiny_cfg):
    world = one_bee_world(tiny_cfg)
    world.load[0, 0] = 100.0
    res = step1(world, HARVEST + 0)
    assert world.harvested[0, 0] and world.score().pollen_lost == 12.0
    assert res.reward[0, 0] == pytest.approx(-10)


@pytest.mark.parametrize("mask, shown", [("rules", 1), ("pays", 0)])
def test_the_pays_mask_leaves_out_a_harvest_into_a_full_load(tiny_cfg, mask, shown):
    """env.action_mask=pays hides a harvest that would keep nothing; it is still allowed
    by the rules (the mask is advice to the policy, not a rule) and plays as under rules."""
    world = one_bee_world(tiny_cfg.replace(**{"env.action_mask": mask}))
    assert world.obs.action_mask[0, 0, HARVEST] == 1
    world.load[0, 0] = 100.0
    world.lose(0, [])   # observe again, now with the full load
    assert world.obs.action_mask[0, 0, HARVEST] == shown
    assert world.obs.action_mask[0, 0, GROOM_OFFLOAD] == 1
    res = step1(world, HARVEST + 0)
    assert not res.invalid[0, 0] and world.harvested[0, 0]
    assert res.reward[0, 0] == pytest.approx(-10)


def test_pay_lost_pollen_restores_the_full_harvest_reward(tiny_cfg):
    world = one_bee_world(tiny_cfg.replace(**{"reward.pay_lost_pollen": True}))
    world.load[0, 0] = 100.0
    assert step1(world, HARVEST + 0).reward[0, 0] == pytest.approx(10 - 10 + 15 * 0.6)


def test_missed_harvest_is_penalised(tiny_cfg):
    world = one_bee_world(tiny_cfg)
    res = step1(world, DO_NOTHING)
    assert res.reward[0, 0] == pytest.approx(-10)
    assert world.energy[0, 0] == E_MAX - 1


# ---------------------------------------------------------------- grooming and energy

def test_offload_empties_the_load_and_is_rewarded_only_when_useful(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(col=3))  # two behind (wrapped): no missed harvest
    world.load[0, 0] = 60.0
    res = step1(world, GROOM_OFFLOAD)
    assert world.load[0, 0] == 0.0 and world.energy[0, 0] == E_MAX - 5
    assert res.reward[0, 0] == pytest.approx(10)
    world.load[0, 0] = 10.0
    res = step1(world, GROOM_OFFLOAD)
    assert world.load[0, 0] == 0.0 and res.reward[0, 0] == 0.0


def test_recharge_restores_full_energy(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(col=3))
    world.energy[0, 0] = 150
    res = step1(world, GROOM_RECHARGE)
    assert world.energy[0, 0] == E_MAX
    assert res.reward[0, 0] == pytest.approx(10)  # useful: energy was below half


def test_low_energy_without_recharge_is_a_missed_recharge(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(col=3))
    world.energy[0, 0] = 150  # below 10% of E_max
    res = step1(world, DO_NOTHING)
    assert res.reward[0, 0] == pytest.approx(-10)


def test_a_bee_keeps_the_energy_to_recharge(tiny_cfg):
    """Recharge costs 5, so an action may spend only down to E_min + 5 = 5."""
    world = one_bee_world(tiny_cfg)            # the flower is in reach and in its window
    world.energy[0, 0], world.load[0, 0] = 14, 10.0
    world.obs = world._observe()               # the mask of the state set by hand
    assert world.obs.action_mask[0, 0].tolist()[:HARVEST + 1] == [1, 1, 1, 0]  # 14 - 10 < 5
    res = step1(world, HARVEST + 0)
    assert res.invalid[0, 0] and not world.harvested[0, 0] and world.energy[0, 0] == 13
    assert step1(world, GROOM_OFFLOAD).reward is not None and world.energy[0, 0] == 8
    for _ in range(3):
        step1(world, DO_NOTHING)
    assert world.energy[0, 0] == 5 and world.alive[0, 0]
    assert world.obs.action_mask[0, 0].tolist()[:HARVEST] == [0, 0, 1]  # only a recharge
    res = step1(world, DO_NOTHING)             # it cannot afford to idle: it recharges
    assert res.invalid[0, 0] and world.energy[0, 0] == E_MAX and world.alive[0, 0]


def test_an_offload_needs_a_load(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(col=3))
    assert world.obs.action_mask[0, 0, GROOM_OFFLOAD] == 0
    assert step1(world, GROOM_OFFLOAD).invalid[0, 0]
    assert world.energy[0, 0] == E_MAX - 1


def test_no_bee_runs_out_of_energy_whatever_it_does(tiny_cfg):
    cfg = tiny_cfg.replace(**{"bee.energy_max": 40})
    from bee_sim.core import generate
    rng = np.random.default_rng(3)
    world = World(cfg, [generate(cfg, s) for s in range(4)])
    floor = cfg.bee.energy_min + cfg.bee.cost.recharge
    forced = 0
    while world.t < world.horizon:
        act = rng.integers(-1, world.n_actions + 1, size=(world.B, world.N))
        act = np.where(act == GROOM_RECHARGE, HARVEST, act)  # never recharge by choice
        before = world.energy.copy()
        world.step(act)
        forced += int(((world.energy == cfg.bee.energy_max) & (before < floor + 1)).sum())
        assert ((world.energy >= floor) & (world.energy <= cfg.bee.energy_max)).all()
    assert forced > 0, "no bee came down to its reserve: the test checks nothing"
    assert sum(world.score(k).failures_energy for k in range(world.B)) == 0


# ---------------------------------------------------------------- invalid actions

@pytest.mark.parametrize("action", [99, -1, HARVEST + 5, 1.5, np.nan])
def test_disallowed_actions_count_as_invalid_and_do_nothing(tiny_cfg, action):
    world = one_bee_world(tiny_cfg)
    res = world.step(np.array([[action]], dtype=float if isinstance(action, float) else int))
    assert res.invalid[0, 0]
    assert world.energy[0, 0] == E_MAX - 1
    assert not world.harvested[0, 0]
    assert world.score().invalid_actions == 1


def test_harvest_out_of_reach_or_twice_is_invalid(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(col=2))
    assert step1(world, HARVEST + 0).invalid[0, 0]      # two columns ahead at t = 0
    assert not step1(world, HARVEST + 0).invalid[0, 0]  # one ahead at t = 1: harvested
    for _ in range(4):
        step1(world, DO_NOTHING)
    assert world.bee_col[0, 0] == 1                     # in reach again, already harvested
    assert step1(world, HARVEST + 0).invalid[0, 0]
    assert world.score().flowers == 1


# ---------------------------------------------------------------- failures, orphans, claims

def claim_world(cfg):
    bees = [(1, 0, 2), (2, 0, None), (3, 0, None)]
    flowers = [dict(row=1, col=3, owner=0), dict(row=4, col=4, owner=2)]
    return World(cfg, [hand_scenario(5, 20, bees, flowers)])


def step_all(world, actions=(0, 0, 0), claims=None):
    return world.step(np.array([actions]), claims)


def test_a_scheduled_failure_stops_the_bee_and_orphans_its_tasks(tiny_cfg):
    world = claim_world(tiny_cfg)
    step_all(world)
    assert world.alive[0, 0] and not world.obs.orphan_mask.any()
    res = step_all(world)
    assert res.failed[0, 0] and not world.alive[0, 0] and world.t == 2
    assert world.obs.orphan_ids[0, 0] == 0 and world.obs.orphan_mask[0, :, 0].all()
    col = world.bee_col[0, 0]
    step_all(world)
    assert world.bee_col[0, 0] == col             # a failed bee stops
    assert world.score().orphans == 1 and world.score().failures_stochastic == 1


def claims_for(world, scores):
    c = np.zeros((1, world.N, world.O))
    c[0, :, 0] = scores
    return c


@pytest.mark.parametrize("scores, winner", [
    ((0.0, 0.7, 0.9), 2),    # best score wins
    ((0.0, 0.8, 0.8), 1),    # ties go to the lower bee id
    ((0.9, 0.6, 0.0), 1),    # a failed bee cannot claim
])
def test_claims_adopt_an_orphan_once(tiny_cfg, scores, winner):
    world = claim_world(tiny_cfg)
    step_all(world)
    step_all(world)
    res = step_all(world, claims=claims_for(world, scores))
    assert world.owner[0, 0] == winner and world.adopted[0, 0]
    assert res.adopted[0].tolist() == [int(i == winner) for i in range(3)]
    assert not world.obs.orphan_mask.any()
    assert 0 in world.obs.task_ids[0, winner].tolist()
    assert world.score().orphans_adopted == 1


def test_claims_at_or_below_the_threshold_adopt_nothing(tiny_cfg):
    world = claim_world(tiny_cfg)
    step_all(world)
    step_all(world)
    step_all(world, claims=claims_for(world, (0.0, 0.5, 0.2)))
    assert world.obs.orphan_mask.any() and world.score().orphans_adopted == 0


def test_an_adopted_orphan_can_be_harvested_by_its_new_owner(tiny_cfg):
    world = claim_world(tiny_cfg)
    step_all(world)
    step_all(world)
    step_all(world, claims=claims_for(world, (0.0, 0.9, 0.0)))
    slot = world.obs.task_ids[0, 1].tolist().index(0)
    while not world.obs.action_mask[0, 1, HARVEST + slot]:
        step_all(world)
    step_all(world, actions=(0, HARVEST + slot, 0))
    assert world.harvested[0, 0]
    assert world.score().orphans_harvested == 1


def test_orphans_before_adoption_are_not_harvestable(tiny_cfg):
    world = claim_world(tiny_cfg)
    step_all(world)
    step_all(world)
    assert 0 not in world.obs.task_ids[0, 1].tolist()


# ---------------------------------------------------------------- cooperation term (eq. 9)

@pytest.mark.parametrize("alt_priority, other_bee_row, rho, phi", [
    (None, 5, 0.6, 15),    # alone, no alternatives: R_none
    (0.6, 5, 0.6, 10),     # alone, alternatives share its priority: R_same
    (0.3, 5, 0.6, 5),      # alone, lower-priority alternative exists: R_alt
    (0.99, 3, 0.6, 5),     # a teammate covers it and it is the lowest: R_low
    (0.3, 3, 0.6, 0),      # a teammate covers it and a lower one exists: nothing
])
def test_cooperation_coefficient(tiny_cfg, alt_priority, other_bee_row, rho, phi):
    flowers = [dict(row=2, col=1, owner=0, priority=rho)]
    if alt_priority is not None:
        flowers.append(dict(row=3, col=4, owner=0, priority=alt_priority))
    bees = [(2, 0, None), (other_bee_row, 3, None)]
    world = World(tiny_cfg, [hand_scenario(6, 10, bees, flowers)])
    res = world.step(np.array([[HARVEST + 0, DO_NOTHING]]))
    assert res.reward[0, 0] == pytest.approx(10 + phi * rho)


def test_waiting_for_a_soft_window_is_not_a_missed_harvest(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=False, t_min=5, t_max=9))
    assert step1(world, DO_NOTHING).reward[0, 0] == 0.0


def test_passing_a_soft_flower_after_its_window_is_a_missed_harvest(tiny_cfg):
    world = one_bee_world(tiny_cfg, dict(hard=False, col=0, t_min=0, t_max=2))
    for _ in range(5):
        step1(world, DO_NOTHING)   # back on the flower at t = 5, window gone
    assert step1(world, DO_NOTHING).reward[0, 0] == pytest.approx((10 - 5) / 10 * -10)
