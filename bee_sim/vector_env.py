"""B scenarios stepped at once with array operations, for training and evaluation.

The same `World` as the single environment, with B > 1: a batched episode gives exactly the
trajectories of B single environments fed the same actions (tests/test_batched.py checks it).
Every scenario has the same horizon, so all B episodes end on the same step.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .config import Config, load_config
from .core import Observation, Scenario, World, generate
from .core.score import Score


class VectorBeeEnv:
    """`reset(seeds)` then `step(actions (B, N), claims (B, N, O) | None)` until `done`."""

    def __init__(self, config: Config | str | None = None, overrides=()):
        self.cfg = config if isinstance(config, Config) else load_config(config, overrides)
        self.world: World | None = None

    @property
    def batch_size(self) -> int:
        return 0 if self.world is None else self.world.B

    def reset(self, seeds: Sequence[int] | None = None,
              scenarios: Sequence[Scenario] | None = None) -> Observation:
        """Start B episodes: one per seed, or on the given scenarios."""
        if scenarios is None:
            if seeds is None:
                raise ValueError("reset needs seeds or scenarios")
            scenarios = [generate(self.cfg, int(s)) for s in seeds]
        self.world = World(self.cfg, scenarios)
        return self.world.obs

    def step(self, actions: np.ndarray, claims: np.ndarray | None = None):
        """-> (obs, reward (B, N), terminated (B, N), done, info).

        `terminated` marks bees that failed this step; `done` is True at the horizon, when
        every episode of the batch ends. `info` holds per-bee `invalid` and `adopted` arrays.
        """
        res = self.world.step(actions, claims)
        info = {"invalid": res.invalid, "adopted": res.adopted, "acted": res.acted}
        return self.world.obs, res.reward, res.failed, res.done, info

    @property
    def active(self) -> np.ndarray:
        """(B, N) True for bees that have not failed."""
        return self.world.alive.copy()

    def scores(self) -> list[Score]:
        return [self.world.score(i) for i in range(self.world.B)]
