"""Scenario generation: seeded, serialisable, and honouring the task-set and failure rules."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from bee_sim.core import NO_FAILURE, Scenario, generate, row_reaches


def digest(scenario: Scenario) -> str:
    return hashlib.sha256(json.dumps(scenario.to_dict(), sort_keys=True).encode()).hexdigest()


def test_same_seed_same_scenario_different_seed_different(default_cfg):
    assert digest(generate(default_cfg, 7)) == digest(generate(default_cfg, 7))
    assert digest(generate(default_cfg, 7)) != digest(generate(default_cfg, 8))


def test_scenario_of_a_seed_is_fixed_across_machines_and_versions(default_cfg):
    """The draw order is part of the format: changing it must be a deliberate version bump."""
    s = generate(default_cfg, 7)
    assert s.bee_row.tolist() == [3, 5, 7, 8, 6, 11, 2, 0, 9, 4]
    assert digest(s)[:16] == GOLDEN_DIGEST_SEED_7


GOLDEN_DIGEST_SEED_7 = "82c99428289aa675"


def test_json_round_trip_is_exact(tmp_path, default_cfg):
    s = generate(default_cfg, 3)
    path = tmp_path / "s.json"
    s.save(path)
    back = Scenario.load(path)
    assert digest(back) == digest(s)
    for name in ("pollen", "priority", "hard", "owner", "fail_step"):
        assert getattr(back, name).dtype == getattr(s, name).dtype


def test_defaults_match_the_paper(default_cfg):
    s = generate(default_cfg, 11)
    assert (s.grid, s.n_bees, s.n_flowers) == (12, 10, 100)
    assert len(np.unique(s.bee_row)) == 10                       # distinct rows
    assert len(np.unique(s.flower_row * 12 + s.flower_col)) == 100  # distinct cells
    assert set(np.unique(s.priority)) <= {0.3, 0.6, 0.99}
    assert s.pollen.min() >= 10 and s.pollen.max() <= 20
    assert 1200 <= s.pollen.sum() <= 1800                         # about 1,500
    assert int(s.hard.sum()) == 30
    assert np.all((s.t_min >= 0) & (s.t_min <= s.t_max) & (s.t_max < s.horizon))


def test_reachable_assignment_gives_each_flower_to_a_bee_that_reaches_it(default_cfg):
    for seed in range(20):
        s = generate(default_cfg, seed)
        reach = row_reaches(s.bee_row[s.owner], s.flower_row)
        assert np.all(reach | s.unreachable())



def test_default_task_sets_fit_the_observation_slots(default_cfg):
    for seed in range(300):
        counts = np.bincount(generate(default_cfg, seed).owner, minlength=10)
        assert counts.max() <= default_cfg.env.max_tasks, f"seed {seed}: {counts}"


def test_random_assignment_is_blind(default_cfg):
    cfg = default_cfg.replace(**{"env.assignment": "random"})
    owners_reach = [row_reaches(s.bee_row[s.owner], s.flower_row).mean()
                    for s in (generate(cfg, seed) for seed in range(10))]
    assert np.mean(owners_reach) < 0.5  # most flowers go to a bee that never passes them


def test_failures_are_presampled_for_the_configured_share(default_cfg):
    for seed in range(20):
        s = generate(default_cfg, seed)
        failing = s.fail_step != NO_FAILURE
        assert failing.sum() == 3
        assert np.all(s.fail_step[failing] >= int(0.1 * s.horizon))


@pytest.mark.parametrize("field, value, message", [
    ("bee_row", [0, 0, 1, 2, 3, 4, 5, 6, 7, 8], "distinct rows"),
    ("owner", [99] * 100, "belongs to a bee"),
])
def test_a_broken_record_is_rejected_with_a_reason(default_cfg, field, value, message):
    data = generate(default_cfg, 1).to_dict()
    data[field] = value
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(data)


# ---------------------------------------------------------------------------- hard presets
# (docs/presets.md): windows in steps, simultaneous failures

def test_window_steps_fix_the_window_length_whatever_the_horizon(default_cfg):
    for T in (200, 1000):
        cfg = default_cfg.replace(**{"env.horizon": T, "flowers.window_steps": [2, 10]})
        for seed in range(5):
            s = generate(cfg, seed)
            held = s.t_max - s.t_min + 1  # steps in the window, inclusive
            clipped = s.t_max == T - 1
            assert np.all((held >= 1) & (held <= 10))
            assert np.all(held[~clipped] >= 2)
            assert held.max() == 10 and (held[~clipped] == 2).any()
            assert np.all(s.t_min <= int(0.9 * T))  # starts are still fractions of T


def test_window_steps_off_draws_the_default_scenarios(default_cfg):
    off = default_cfg.replace(**{"flowers.window_steps": [0, 0]})
    assert digest(generate(off, 7))[:16] == GOLDEN_DIGEST_SEED_7


def test_window_steps_change_the_window_ends_only(default_cfg):
    """Paired with the default: the same flowers, owners, hard flags and failures."""
    steps = default_cfg.replace(**{"flowers.window_steps": [4, 20]})
    for seed in range(5):
        a, b = generate(default_cfg, seed).to_dict(), generate(steps, seed).to_dict()
        assert a["t_max"] != b["t_max"]
        assert {k for k in a if a[k] != b[k]} == {"t_max"}


def test_failures_together_share_one_step_and_pick_the_same_bees(default_cfg):
    together = default_cfg.replace(**{"failures.together": True, "failures.fraction": 0.5})
    apart = default_cfg.replace(**{"failures.fraction": 0.5})
    lo = int(0.1 * default_cfg.env.horizon)
    for seed in range(20):
        s, a = generate(together, seed), generate(apart, seed)
        failing = s.fail_step != NO_FAILURE
        assert failing.sum() == 5
        assert np.array_equal(failing, a.fail_step != NO_FAILURE)  # the same draw of bees
        assert len(np.unique(s.fail_step[failing])) == 1
        assert s.fail_step[failing][0] >= lo
        # everything drawn before the failures is the default's
        assert np.array_equal(s.owner, a.owner) and np.array_equal(s.t_max, a.t_max)


def test_failures_together_with_no_failing_bee(default_cfg):
    cfg = default_cfg.replace(**{"failures.together": True, "failures.fraction": 0.0})
    assert np.all(generate(cfg, 3).fail_step == NO_FAILURE)
