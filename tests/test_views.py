"""An agent's own view of the orphan list (bee_sim.core.views) against the world's.

An agent process builds the orphan list's features from the shared `orphans` topic alone; the
world builds them in its compiled step. Distributed play equals in-process play only if the
two agree on every value, at every step, for every bee.
"""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.config import load_config
from bee_sim.core import World, generate
from bee_sim.core.views import flower_static, orphan_view
from bee_sim.policies import make_policy


@pytest.mark.parametrize("preset,overrides", [
    ("default", {"failures.fraction": 0.6}),
    ("failures_together", {}),
    ("tiny", {"failures.fraction": 0.7, "env.max_orphans": 3}),
])
def test_the_agents_view_of_the_orphan_list_is_the_worlds(preset, overrides):
    cfg = load_config(preset).replace(**overrides)
    scenario = generate(cfg, 11)
    world = World(cfg, [scenario])
    policy = make_policy("greedy", cfg, seed=11)
    policy.reset(11)
    s = scenario
    static = flower_static(s.flower_row, s.flower_col, s.t_min, s.t_max, s.priority, s.hard,
                           s.grid, s.horizon)
    seen_orphans = 0
    while world.t < world.horizon:
        listed = np.flatnonzero(~world.harvested[0] & ~world.alive[0, world.owner[0]])
        for i in range(world.N):
            ids, feats, mask = orphan_view(listed, static[listed], s.flower_row[listed],
                                           s.flower_col[listed], int(world.bee_row[0, i]),
                                           int(world.bee_col[0, i]), world.t, world.horizon,
                                           world.grid, cfg.env.max_orphans)
            assert np.array_equal(ids, world.obs.orphan_ids[0]), f"step {world.t}"
            assert np.array_equal(feats, world.obs.orphans[0, i]), f"step {world.t}, bee {i}"
            assert np.array_equal(mask, world.obs.orphan_mask[0, i]), f"step {world.t}"
        seen_orphans += int(world.obs.orphan_mask[0, 0].sum())
        world.step(policy.act(world.obs)[0])
    assert seen_orphans > 0, "the case never had an orphan: it tests nothing"
