"""The oracle MILP against exhaustive search: on tiny worlds with tight energy it must equal
the best of every play the world allows (bee_sim.milp.exhaustive), and replay to it.

A fixed set of worlds runs by default; `pytest -m slow tests/test_oracle_exhaustive.py`
draws a larger fresh set (its seed is printed; BEE_SIM_SEED=<seed> repeats it).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
from conftest import hand_scenario

from bee_sim.config import Config, load_config
from bee_sim.core import GROOM_RECHARGE, Scenario, generate
from bee_sim.milp import SolveOptions, solve_variants
from bee_sim.milp.exhaustive import SearchTooLargeError, best_pollen

pytestmark = pytest.mark.milp

MAX_BRANCHES = 100_000


def tiny_world(seed: int) -> tuple[Config, Scenario]:
    """A random tiny world: 1-3 bees, a 3x3 or 4x4 grid, 2-5 flowers, T = 5-9, energy for a
    few actions, random windows, capacity, costs and failures."""
    r = np.random.default_rng(seed)
    grid = int(r.choice([3, 4]))
    e_max = int(r.integers(8, 40))
    e_min = int(r.integers(0, 3))
    idle = int(r.integers(0, 3))
    flowers = int(r.integers(2, 6))
    cfg = load_config("default", {
        "env.grid": grid, "env.bees": int(r.integers(1, 4)), "env.flowers": flowers,
        "env.horizon": int(r.integers(5, 10)), "env.max_tasks": flowers,
        "env.max_orphans": flowers,
        "bee.energy_max": e_max, "bee.energy_min": e_min if e_min + idle <= e_max else 0,
        "bee.capacity": int(r.integers(5, 40)), "bee.cost.do_nothing": idle,
        "bee.cost.offload": int(r.integers(1, 7)), "bee.cost.recharge": int(r.integers(1, 7)),
        "bee.cost.harvest": int(r.integers(2, 13)),
        "flowers.pollen": [1, 20], "flowers.window_start": [0.0, 0.7],
        "flowers.window_length": [0.1, float(r.uniform(0.2, 1.0))],
        "flowers.hard_fraction": float(r.choice([0.0, 0.5, 1.0])),
        "flowers.soft_early_yield": float(r.choice([0.0, 0.5])),
        "failures.fraction": float(r.choice([0.0, 0.5, 1.0])), "failures.onset": [0.0, 0.6],
        "failures.p_fail": 0.5})
    return cfg, generate(cfg, seed)


def check_worlds(seeds: range | list[int]) -> None:
    skipped, recharged = [], 0
    for seed in seeds:
        cfg, scenario = tiny_world(seed)
        try:
            best = best_pollen(cfg, scenario, max_branches=MAX_BRANCHES).pollen
        except SearchTooLargeError:
            skipped.append(seed)
            continue
        res = solve_variants(cfg, scenario, ("oracle",), SolveOptions(time_limit=60))["oracle"]
        assert res.solution.optimal, seed
        assert res.solution.pollen == pytest.approx(best, abs=1e-6), (
            f"world {seed}: the oracle says {res.solution.pollen}, exhaustive search {best}")
        assert res.matches, f"world {seed}: the oracle's plan does not replay to its objective"
        recharged += bool((res.solution.plan.kind == GROOM_RECHARGE).any())
    assert len(skipped) <= len(seeds) // 10, f"too many worlds too large to search: {skipped}"
    assert recharged > len(seeds) // 10, "energy rarely binds: the set does not test it"


def test_exhaustive_search_finds_the_known_optimum(tiny_cfg):
    """E_max 20, harvest 10, recharge 5, six flowers in a row: a bee keeps 5 to recharge, so
    it can harvest only every other step, H R H R H R, and stores 60; the oracle too."""
    cfg = tiny_cfg.replace(**{"bee.energy_max": 20, "bee.capacity": 1000, "env.bees": 1,
                              "env.flowers": 6})
    scenario = hand_scenario(6, 6, [(1, 0, None)],
                             [dict(row=1, col=c, owner=0, pollen=20.0) for c in range(6)])
    assert best_pollen(cfg, scenario).pollen == 60.0
    res = solve_variants(cfg, scenario, ("oracle",))["oracle"]
    assert res.solution.pollen == 60.0 and res.matches


def test_the_oracle_equals_exhaustive_search_on_tiny_worlds():
    check_worlds(range(200))


@pytest.mark.slow
def test_the_oracle_equals_exhaustive_search_on_fresh_worlds():
    seed = int(os.environ.get("BEE_SIM_SEED", time.time_ns() % 2**31))
    print(f"fresh tiny worlds from seed {seed} (BEE_SIM_SEED={seed} repeats them)")
    check_worlds(list(range(seed, seed + 500)))
