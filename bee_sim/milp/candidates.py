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
from ..core.reach import in_reach, row_reaches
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
    N, T, g = scenario.n_bees, scenario.horizon, scenario.grid
    failures = variant == ORACLE
    active = active_steps(scenario, failures)
    cols = bee_columns(scenario)                                              # (N, T)
    steps = np.arange(T)
    owner_active = active[scenario.owner]                                     # (M,)
    orphaned_from = np.where(owner_active < T, owner_active + 1, T)           # first harvest step
    frac = share(steps[:, None], scenario.t_min[None, :], scenario.t_max[None, :],
                 scenario.hard[None, :], cfg.flowers)
    value = frac * scenario.pollen[None, :]                                   # (T, M)
    in_window = ((scenario.t_min[None, :] <= steps[:, None])
                 & (steps[:, None] <= scenario.t_max[None, :]))
    parts = []
    # one bee at a time, over the flowers its row passes: (T, m) arrays, not (N, T, M)
    for i in range(N):
        near = row_reaches(scenario.bee_row[i], scenario.flower_row)
        if not failures:
            near &= scenario.owner == i
        fl = np.flatnonzero(near)
        reach = in_reach(scenario.bee_row[i], cols[i, :, None], scenario.flower_row[None, fl],
                         scenario.flower_col[None, fl], g)                    # (T, m)
        adopt = ((scenario.owner[fl] != i)[None, :]
                 & (steps[:, None] >= orphaned_from[None, fl]))
        allowed = (scenario.owner[fl] == i)[None, :] | adopt
        keep = reach & (steps < active[i])[:, None] & allowed & (value[:, fl] > 0)
        t, k = np.nonzero(keep)
        parts.append((np.full(len(t), i), t, fl[k], adopt[t, k]))
    b, t, j, adopted = (np.concatenate(a) for a in zip(*parts, strict=True))
    return Candidates(variant=variant, bee=b.astype(np.int64), step=t.astype(np.int64),
                      flower=j.astype(np.int64), pollen=value[t, j], in_window=in_window[t, j],
                      adopt=adopted, active=active, n_bees=N, n_flowers=scenario.n_flowers,
                      horizon=T)
