"""The compiled step (bee_sim/core/kernels.py) against the array form it replaced.

The kernels are the world's rules in loops; `reference_world.World` is the same rules in
numpy arrays, as they stood before. Both step the same scenarios under the same actions and
must agree on every observation, reward, counter and score, bit for bit.
"""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from reference_world import World as ArrayWorld

from bee_sim.config import load_config
from bee_sim.core import World, generate, harvest, in_reach, kernels
from bee_sim.core.reach import (
    column_gap,
    column_gap_at,
    in_reach_at,
    row_reaches,
    row_reaches_at,
    steps_until_reach,
    steps_until_reach_at,
)

PRESETS = ["tiny", "default", "all_hard", "tight_energy", "tight_capacity", "window_steps",
           "failures_together"]
# each preset also under a tight energy budget with a soft early yield, and with a small
# load and the lost pollen paid: the branches the presets alone seldom reach
VARIANTS = [{}, {"bee.energy_max": 40, "flowers.soft_early_yield": 0.3},
            {"reward.pay_lost_pollen": True, "bee.capacity": 30}]


def test_the_scalar_window_rule_is_the_array_rule_on_every_case():
    t, lo, hi = np.meshgrid(np.arange(8), np.arange(8), np.arange(8), indexing="ij")
    keep = lo <= hi
    t, lo, hi = t[keep], lo[keep], hi[keep]
    for hard, (early, late) in itertools.product((False, True), ((0.0, 0.5), (0.3, 0.0))):
        flowers = load_config("tiny").replace(**{"flowers.soft_early_yield": early,
                                                 "flowers.soft_late_yield": late}).flowers
        share = harvest.share(t, lo, hi, hard, flowers)
        keep_up = harvest.not_to_pass_up(t, lo, hi, hard, flowers)
        for k in range(t.size):
            args = (int(t[k]), int(lo[k]), int(hi[k]), hard)
            assert harvest.share_at(*args, early, late) == share[k], args
            assert harvest.not_to_pass_up_at(*args, late) == keep_up[k], args


def test_the_scalar_reach_is_the_array_reach_on_every_cell():
    g = 6
    br, bc, fr, fc = np.meshgrid(*[np.arange(g)] * 4, indexing="ij")
    ref = in_reach(br, bc, fr, fc, g)
    got = np.vectorize(lambda *a: in_reach_at(*a, g))(br, bc, fr, fc)
    np.testing.assert_array_equal(got, ref)
    ahead = steps_until_reach(br, bc, fr, fc, g)
    got = np.vectorize(lambda *a: steps_until_reach_at(*a, g))(br, bc, fr, fc)
    np.testing.assert_array_equal(got, ahead)
    np.testing.assert_array_equal(np.vectorize(row_reaches_at)(br, fr), row_reaches(br, fr))
    np.testing.assert_array_equal(np.vectorize(lambda a, b: column_gap_at(a, b, g))(bc, fc),
                                  column_gap(bc, fc, g))


def test_the_kernels_sum_a_row_as_numpy_does():
    kernels.compile_kernels()
    rng = np.random.default_rng(0)
    for n in [*range(1, 40), 127, 128, 129, 300, 1000, 1031]:
        rows = rng.standard_normal((3, n)) * 10.0 ** rng.integers(-3, 5, (3, n))
        expected = rows.sum(axis=1)
        assert [kernels._sum(r) for r in rows] == list(expected), n


def _assert_same(world: World, ref: ArrayWorld, where: str) -> None:
    for field in ("bee", "tasks", "task_mask", "orphans", "orphan_mask", "action_mask",
                  "task_ids", "orphan_ids"):
        got, want = getattr(world.obs, field), getattr(ref.obs, field)
        assert got.dtype == want.dtype, (where, field)
        np.testing.assert_array_equal(got, want, err_msg=f"{where}: {field}")
    for key, want in ref.stats.items():
        np.testing.assert_array_equal(world.stats[key], want, err_msg=f"{where}: {key}")
    for name in ("energy", "load", "alive", "cause", "failed_at", "bee_col", "harvested",
                 "harvested_at", "owner", "adopted", "priority_harvested"):
        np.testing.assert_array_equal(getattr(world, name), getattr(ref, name),
                                      err_msg=f"{where}: {name}")


@pytest.mark.parametrize("preset", PRESETS)
def test_the_compiled_step_is_the_array_step_bit_for_bit(preset):
    base = load_config(preset)
    for v, variant in enumerate(VARIANTS):
        cfg = base.replace(**{**variant, "env.horizon": min(base.env.horizon, 120)})
        for masked in (True, False):
            rng = np.random.default_rng(10 * v + masked)
            scenarios = [generate(cfg, 1000 * v + 10 * masked + k) for k in range(3)]
            world, ref = World(cfg, scenarios), ArrayWorld(cfg, scenarios)
            _assert_same(world, ref, f"{preset} {variant} reset")
            while ref.t < ref.horizon:
                if masked:   # the mask's choices, and some of everything else
                    keys = rng.random(ref.obs.action_mask.shape)
                    actions = np.where(ref.obs.action_mask > 0, keys, -1).argmax(-1)
                else:
                    actions = rng.integers(-1, ref.n_actions + 1, size=(ref.B, ref.N))
                claims = rng.random((ref.B, ref.N, ref.O))
                got, want = world.step(actions, claims), ref.step(actions, claims)
                where = f"{preset} {variant} masked={masked} t={ref.t}"
                for field in ("reward", "acted", "failed", "invalid", "adopted"):
                    np.testing.assert_array_equal(getattr(got, field), getattr(want, field),
                                                  err_msg=f"{where}: {field}")
                assert got.done == want.done
                _assert_same(world, ref, where)
            assert [world.score(b) for b in range(3)] == [ref.score(b) for b in range(3)]


def test_numba_is_imported_by_the_first_world_not_by_the_core():
    """A bee's agent process uses the core's rules and policies but never steps a World:
    it must not pay numba's import."""
    code = ("import sys; import bee_sim.core, bee_sim.policies, bee_sim.env; "
            "assert 'numba' not in sys.modules, 'numba imported without a World'; "
            "from bee_sim.config import load_config; from bee_sim.core import World, generate; "
            "cfg = load_config('tiny'); World(cfg, [generate(cfg, 0)]); "
            "assert 'numba' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
