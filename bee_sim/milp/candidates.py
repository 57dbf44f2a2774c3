"""What each bee could harvest at each step: the (bee, step, flower) triples of the MILP.

Bee trajectories are fixed by the rules (one column per step, wrapping), so the paper's
replicated grids are exactly the list of steps at which a flower is in reach of a bee. This
module lists those triples from the core's own data and its one reach rule
(`core.reach.in_reach`), with the pollen a harvest there would give; it re-derives no rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..core.harvest import share
from ..core.reach import in_reach
from ..core.scenario import NO_FAILURE, Scenario

PAPER, ORACLE = "paper", "oracle"
VARIANTS_SOLVED = (PAPER, ORACLE)


def bee_columns(scenario: Scenario, horizon: int | None = None) -> np.ndarray:
    """(N, T) column of each bee at the start of each step while it is active.

    The world moves every active bee one column per step, wrapping (rules 1 and 7), and acts
    at the step-t position before the move; a bee that has failed no longer acts, so the
    value for its later steps does not matter. `tests/test_milp.py` checks this against World.
    """
    T = scenario.horizon if horizon is None else horizon
    return (scenario.bee_col[:, None] + np.arange(T)[None, :]) % scenario.grid


def active_steps(scenario: Scenario, failures: bool) -> np.ndarray:
    """(N,) number of steps each bee acts: all T, or up to its pre-sampled failure step."""
    T = scenario.horizon
    steps = np.full(scenario.n_bees, T, dtype=np.int64)
    if failures:
        failing = scenario.fail_step != NO_FAILURE
        steps[failing] = np.minimum(scenario.fail_step[failing], T)
    return steps


@dataclass(frozen=True, eq=False)
class Candidates:
    """The harvest options of one scenario under one variant, one row per (bee, step, flower).

    `adopt` marks options on a flower the bee would first have to adopt as an orphan
    (oracle only): possible from the step after its owner fails (claimed at the failure
    step, adopted at its end, harvestable next step).
    """
    variant: str
    bee: np.ndarray        # (E,) int64
    step: np.ndarray       # (E,) int64
    flower: np.ndarray     # (E,) int64
    pollen: np.ndarray     # (E,) float64, what the harvest gives (full, or soft-late share)
    in_window: np.ndarray  # (E,) bool
    adopt: np.ndarray      # (E,) bool
    active: np.ndarray     # (N,) steps each bee acts in this variant
    n_bees: int
    n_flowers: int
    horizon: int

    def __len__(self) -> int:
        return len(self.bee)


def candidates(cfg: Config, scenario: Scenario, variant: str) -> Candidates:
    """List the harvest options of `variant`:

    - paper: no failures; bee i may harvest only its own task set (owner == i);
    - oracle: failures at their pre-sampled steps; bee i may harvest its own tasks and, from
      the step after bee k fails, any task of k (an orphan it would claim at k's failure step).

    A hard flower outside its window gives nothing and stays unharvested, so it has no option
    there; a soft flower gives `soft_early_yield` of its pollen before its window and
    `soft_late_yield` after it (an option only where that share is above zero).
    """
    if variant not in VARIANTS_SOLVED:
        raise ValueError(f"unknown MILP variant {variant!r}: expected one of "
                         f"{', '.join(VARIANTS_SOLVED)}")
    N, M, T, g = scenario.n_bees, scenario.n_flowers, scenario.horizon, scenario.grid
    failures = variant == ORACLE
    active = active_steps(scenario, failures)
    cols = bee_columns(scenario)                                              # (N, T)
    reach = in_reach(scenario.bee_row[:, None, None], cols[:, :, None],
                     scenario.flower_row[None, None, :], scenario.flower_col[None, None, :],
                     g)                                                       # (N, T, M)
    steps = np.arange(T)
    alive = steps[None, :] < active[:, None]                                  # (N, T)
    own = scenario.owner[None, :] == np.arange(N)[:, None]                    # (N, M)
    allowed = own[:, None, :] & np.ones((1, T, 1), bool)
    adopt = np.zeros_like(allowed)
    if failures:
        owner_active = active[scenario.owner]                                 # (M,)
        orphaned_from = np.where(owner_active < T, owner_active + 1, T)       # first harvest step
        adopt = (~own[:, None, :]) & (steps[None, :, None] >= orphaned_from[None, None, :])
        allowed = allowed | adopt
    in_window = ((scenario.t_min[None, None, :] <= steps[None, :, None])
                 & (steps[None, :, None] <= scenario.t_max[None, None, :]))
    frac = share(steps[None, :, None], scenario.t_min[None, None, :],
                 scenario.t_max[None, None, :], scenario.hard[None, None, :], cfg.flowers)
    value = frac * scenario.pollen[None, None, :]
    keep = reach & alive[:, :, None] & allowed & (value > 0)
    b, t, j = np.nonzero(keep)
    return Candidates(variant=variant, bee=b.astype(np.int64), step=t.astype(np.int64),
                      flower=j.astype(np.int64), pollen=value[0, t, j],
                      in_window=in_window[0, t, j],
                      adopt=adopt[b, t, j], active=active, n_bees=N, n_flowers=M, horizon=T)
