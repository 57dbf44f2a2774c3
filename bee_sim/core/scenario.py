"""Scenarios: one world instance, drawn from (config, seed) and fixed for the whole episode.

A scenario fixes every flower, every bee's start, the task sets and every failure step, so the
only thing left to an episode is the bees' actions. It is a plain record that round-trips
through JSON; the same seed draws the same scenario on any machine (PCG64, fixed draw order).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..config import Config
from .reach import row_reaches

NO_FAILURE = -1
SCENARIO_VERSION = 1


@dataclass(frozen=True, eq=False)
class Scenario:
    seed: int
    grid: int
    horizon: int
    flower_row: np.ndarray    # (M,) int64
    flower_col: np.ndarray    # (M,) int64
    pollen: np.ndarray        # (M,) float64, p_j
    priority: np.ndarray      # (M,) float64, rho_j
    t_min: np.ndarray         # (M,) int64, first step of the window
    t_max: np.ndarray         # (M,) int64, last step of the window (inclusive)
    hard: np.ndarray          # (M,) bool, w_j
    owner: np.ndarray         # (M,) int64, the bee whose task set holds the flower
    bee_row: np.ndarray       # (N,) int64
    bee_col: np.ndarray       # (N,) int64, column at step 0
    fail_step: np.ndarray     # (N,) int64, the step the bee fails at, or NO_FAILURE

    @property
    def n_bees(self) -> int:
        return len(self.bee_row)

    @property
    def n_flowers(self) -> int:
        return len(self.flower_row)

    def unreachable(self) -> np.ndarray:
        """Flowers that no bee's row can ever reach (they still belong to some task set)."""
        return np.asarray(~row_reaches(self.bee_row[:, None],
                                       self.flower_row[None, :]).any(axis=0))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"version": SCENARIO_VERSION}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.tolist() if isinstance(value, np.ndarray) else value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        data = dict(data)
        version = data.pop("version", None)
        if version != SCENARIO_VERSION:
            raise ValueError(f"scenario version {version!r}, expected {SCENARIO_VERSION}")
        kinds = {"pollen": np.float64, "priority": np.float64, "hard": bool}
        values: dict[str, Any] = {}
        for f in fields(cls):
            if f.name not in data:
                raise ValueError(f"scenario: missing field {f.name!r}")
            raw = data[f.name]
            values[f.name] = (int(raw) if f.name in ("seed", "grid", "horizon")
                              else np.asarray(raw, dtype=kinds.get(f.name, np.int64)))
        scenario = cls(**values)
        scenario.check()
        return scenario

    def save(self, path: str | os.PathLike[str]) -> None:
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Scenario:
        with open(path) as fh:
            return cls.from_dict(json.load(fh))

    def check(self) -> None:
        """Reject a record that breaks the world's invariants (e.g. one read from a file)."""
        g, n, m = self.grid, self.n_bees, self.n_flowers
        for name in ("flower_col", "pollen", "priority", "t_min", "t_max", "hard", "owner"):
            if getattr(self, name).shape != (m,):
                raise ValueError(f"scenario: {name} has shape {getattr(self, name).shape}, "
                                 f"expected ({m},)")
        for name in ("bee_col", "fail_step"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"scenario: {name} has shape {getattr(self, name).shape}, "
                                 f"expected ({n},)")
        cells = self.flower_row * g + self.flower_col
        checks = [
            ("flower positions lie on the grid",
             np.all((self.flower_row >= 0) & (self.flower_row < g)
                    & (self.flower_col >= 0) & (self.flower_col < g))),
            ("flowers sit on distinct cells", len(np.unique(cells)) == m),
            ("bees start on the grid", np.all((self.bee_row >= 0) & (self.bee_row < g)
                                              & (self.bee_col >= 0) & (self.bee_col < g))),
            ("bees start on distinct rows", len(np.unique(self.bee_row)) == n),
            ("every flower belongs to a bee", np.all((self.owner >= 0) & (self.owner < n))),
            ("windows are ordered inside the horizon", np.all((self.t_min >= 0)
                                                              & (self.t_min <= self.t_max)
                                                              & (self.t_max < self.horizon))),
            ("pollen is not negative", np.all(self.pollen >= 0)),
        ]
        for what, ok in checks:
            if not ok:
                raise ValueError(f"scenario: expected {what}")


def generate(cfg: Config, seed: int) -> Scenario:
    """Draw the scenario of `seed` under `cfg` (the draw order below is part of the format)."""
    e, fl, fa = cfg.env, cfg.flowers, cfg.failures
    g, n, m, horizon = e.grid, e.bees, e.flowers, e.horizon
    rng = np.random.default_rng(seed)

    bee_row = rng.choice(g, size=n, replace=False).astype(np.int64)
    bee_col = rng.integers(0, g, size=n, dtype=np.int64)

    cells = rng.choice(g * g, size=m, replace=False).astype(np.int64)
    flower_row, flower_col = cells // g, cells % g
    pollen = rng.integers(fl.pollen[0], fl.pollen[1] + 1, size=m).astype(np.float64)
    weights = np.asarray(fl.priority_weights, dtype=np.float64)
    priority = np.asarray(fl.priorities, dtype=np.float64)[
        rng.choice(len(weights), size=m, p=weights / weights.sum())]
    start = rng.uniform(fl.window_start[0], fl.window_start[1], size=m)
    t_min = np.minimum(np.floor(start * horizon).astype(np.int64), horizon - 1)
    if fl.window_steps[1] > 0:
        # lengths in steps, whatever T: uniform integers lo..hi from the same uniform draws
        # as the fractions (so every later draw is the default's)
        lo_k, hi_k = fl.window_steps
        steps = np.minimum(lo_k + np.floor(rng.random(size=m) * (hi_k - lo_k + 1)), hi_k)
        t_max = np.minimum(t_min + steps.astype(np.int64) - 1, horizon - 1)
    else:  # lengths in fractions of T
        length = rng.uniform(fl.window_length[0], fl.window_length[1], size=m)
        t_max = np.minimum(np.floor((start + length) * horizon).astype(np.int64), horizon - 1)
        t_max = np.maximum(t_max, t_min)
    hard = np.zeros(m, dtype=bool)
    hard[rng.choice(m, size=round(fl.hard_fraction * m), replace=False)] = True

    owner = _assign(e.assignment, bee_row, flower_row, rng)

    fail_step = np.full(n, NO_FAILURE, dtype=np.int64)
    failing = rng.choice(n, size=round(fa.fraction * n), replace=False)
    lo = int(np.floor(fa.onset[0] * horizon))
    hi = max(lo, int(np.floor(fa.onset[1] * horizon)))
    draws = min(1, len(failing)) if fa.together else len(failing)  # together: one step for all
    onset = rng.integers(lo, hi + 1, size=draws)
    fail_step[failing] = onset + rng.geometric(fa.p_fail, size=draws) - 1

    scenario = Scenario(seed=int(seed), grid=g, horizon=horizon, flower_row=flower_row,
                        flower_col=flower_col, pollen=pollen, priority=priority, t_min=t_min,
                        t_max=t_max, hard=hard, owner=owner, bee_row=bee_row, bee_col=bee_col,
                        fail_step=fail_step)
    scenario.check()
    return scenario


def _assign(mode: str, bee_row: np.ndarray, flower_row: np.ndarray,
            rng: np.random.Generator) -> np.ndarray:
    """Pre-assign each flower to exactly one bee (the task sets T_i)."""
    n, m = len(bee_row), len(flower_row)
    if mode == "random":  # the paper's blind assignment
        return rng.integers(0, n, size=m, dtype=np.int64)
    # reachable: each flower to the least-loaded bee whose row reaches it; seeded ties
    order = rng.permutation(m)
    rank = rng.permutation(n).tolist()  # tie-break: lower rank wins
    rows = np.unique(flower_row)
    can = row_reaches(bee_row[:, None], rows[None, :])  # (N, rows)
    everyone = list(range(n))  # nobody reaches a flower: it still needs an owner
    by_row = {int(r): np.flatnonzero(can[:, k]).tolist() or everyone
              for k, r in enumerate(rows)}
    load = [0] * n
    owner = [0] * m
    frow = flower_row.tolist()
    for j in order.tolist():  # sequential: each choice sees the loads before it
        best = min(by_row[frow[j]], key=lambda i: (load[i], rank[i]))
        owner[j] = best
        load[best] += 1
    return np.array(owner, dtype=np.int64)
