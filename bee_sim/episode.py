"""One in-process episode: a scenario, a policy, the core world, and a record of what happened."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .config import Config
from .core import Scenario, Turn, World, generate, play
from .core.score import Score
from .policies import Policy


@dataclass
class EpisodeResult:
    scenario: Scenario
    score: Score
    actions: np.ndarray                  # (T, N) int64: the action applied (0 where a bee idled)
    rewards: np.ndarray                  # (T, N) float64
    adoptions: list[tuple[int, int, int]] = field(default_factory=list)  # (step, bee, flower)


def run_episode(cfg: Config, policy: Policy, seed: int | None = None, *,
                scenario: Scenario | None = None,
                on_step: Callable[[World], None] | None = None) -> EpisodeResult:
    """Play one episode of `policy` on the scenario of `seed` (or on `scenario`).

    `on_step(world)` is called after reset and after every step (rendering, progress).
    """
    if scenario is None:
        if seed is None:
            raise ValueError("run_episode needs a seed or a scenario")
        scenario = generate(cfg, seed)
    world = World(cfg, [scenario])
    policy.reset(scenario.seed)
    T, N = world.horizon, world.N
    actions = np.zeros((T, N), dtype=np.int64)
    rewards = np.zeros((T, N))
    adoptions: list[tuple[int, int, int]] = []
    owner = world.owner[0].copy()

    def keep(world: World, turn: Turn) -> None:
        res = turn.result
        actions[turn.t] = np.where(res.acted[0], turn.actions[0], 0)
        rewards[turn.t] = res.reward[0]
        if res.adopted.any():
            adoptions.extend((turn.t, int(world.owner[0, j]), int(j))
                             for j in np.flatnonzero(world.owner[0] != owner))
        owner[:] = world.owner[0]
        if on_step:
            on_step(world)

    if on_step:
        on_step(world)
    play(world, policy, on_step=keep)
    return EpisodeResult(scenario=scenario, score=world.score(0), actions=actions,
                         rewards=rewards, adoptions=adoptions)
