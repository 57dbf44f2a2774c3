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
