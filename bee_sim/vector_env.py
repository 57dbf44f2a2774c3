"""B scenarios stepped at once, for training and evaluation.

The same `World` as the single environment, with B > 1: a batched episode gives exactly the
trajectories of B single environments fed the same actions (tests/test_batched.py checks it).
Rows may have different horizons. By default the batch runs in lockstep: a row that reaches
its horizon waits (its bees do nothing, its reward is 0) until every row has, and `done`
says when. With `auto_reset=True` a row that ends starts its next episode at once, as in
gymnasium's vector envs and VMAS, so no row waits for the slowest.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .config import Config, load_config
from .core import Observation, Scenario, World, generate
from .core.score import Score


class VectorBeeEnv:
    """`reset(seeds)` then `step(actions (B, N), claims (B, N, O) | None)`.

    With `auto_reset`, the episode that follows a row's episode is drawn from the next
    unused seed, counting up from the largest seed `reset` was given (or from 0 after a
    reset on scenarios), in row order within a step: a run is reproducible from its seeds.
    """

    def __init__(self, config: Config | str | None = None, overrides: Any = (), *,
                 auto_reset: bool = False):
        self.cfg = config if isinstance(config, Config) else load_config(config, overrides)
        if isinstance(config, Config) and overrides:
            self.cfg = config.replace(**dict(overrides))
        self.auto_reset = auto_reset
        self.world: World | None = None
        self.next_seed = 0
        self._configs: dict[int, Config] = {}   # per horizon, for the rows' next scenarios

    @property
    def batch_size(self) -> int:
        return 0 if self.world is None else self.world.B

    def reset(self, seeds: Sequence[int] | None = None,
              scenarios: Sequence[Scenario] | None = None,
              horizons: Sequence[int] | None = None) -> Observation:
        """Start B episodes: one per seed (each of its own horizon if `horizons` is given),
        or on the given scenarios."""
        if scenarios is None:
            if seeds is None:
                raise ValueError("reset needs seeds or scenarios")
            seeds = [int(s) for s in seeds]
            if horizons is None:
                horizons = [self.cfg.env.horizon] * len(seeds)
            if len(horizons) != len(seeds):
                raise ValueError(f"{len(horizons)} horizons for {len(seeds)} seeds")
            scenarios = [generate(self._config(int(h)), s)
                         for s, h in zip(seeds, horizons, strict=True)]
            self.next_seed = max(seeds, default=-1) + 1
        elif horizons is not None or seeds is not None:
            raise ValueError("give seeds (and horizons) or scenarios, not both")
        else:
            self.next_seed = 0
        self.world = World(self.cfg, scenarios)
        return self.world.obs

    def _config(self, horizon: int) -> Config:
        if horizon == self.cfg.env.horizon:
            return self.cfg
        if horizon not in self._configs:
            self._configs[horizon] = self.cfg.replace(**{"env.horizon": horizon})
        return self._configs[horizon]

    def step(self, actions: np.ndarray, claims: np.ndarray | None = None):
        """-> (obs, reward (B, N), terminated (B, N), done, info).

        `terminated` marks bees that failed this step. Lockstep: `done` is True once every
        row has reached its horizon. `auto_reset`: `done` (B,) marks the rows whose episode
        ended at this step; `obs` holds their next episode's first observation, and
        `info["final_scores"]` {row: Score} and `info["final_observation"]` (the ended
        rows' last observation, in row order) what they ended with. `info` always holds
        per-bee `invalid`, `adopted` and `acted` arrays.
        """
        if self.world is None:
            raise RuntimeError("call reset() before step()")
        w = self.world
        res = w.step(actions, claims)
        info: dict[str, Any] = {"invalid": res.invalid, "adopted": res.adopted,
                                "acted": res.acted}
        if not self.auto_reset:
            return w.obs, res.reward, res.failed, res.done, info
        done = res.ended
        rows = np.flatnonzero(done)
        info["final_scores"] = {int(r): w.score(int(r)) for r in rows}
        if rows.size:
            info["final_observation"] = Observation(
                **{f: getattr(w.obs, f)[rows].copy() for f in Observation.__dataclass_fields__})
            seeds = range(self.next_seed, self.next_seed + rows.size)
            self.next_seed += rows.size
            w.reset_rows(rows, [generate(self._config(int(w.horizons[r])), s)
                                for r, s in zip(rows, seeds, strict=True)])
        return w.obs, res.reward, res.failed, done, info

    @property
    def active(self) -> np.ndarray:
        """(B, N) True for bees that have not failed."""
        return self.world.alive.copy()

    def state(self) -> np.ndarray:
        """(B, World.state_size) float32: the whole world per row, for a centralised critic."""
        if self.world is None:
            raise RuntimeError("call reset() before state()")
        return self.world.state()

    def scores(self) -> list[Score]:
        return [self.world.score(i) for i in range(self.world.B)]
