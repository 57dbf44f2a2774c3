"""The play loop, written once: an actor acts on the world's observation until the horizon.

Every caller that plays whole episodes (the in-process episode, the renderer, the study's
cells, the MILP plan replay, the learners' evaluation, the retasking net's labels) runs this
loop and hooks into it through `on_step`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .world import Observation, StepResult, World


class Actor(Protocol):
    """Anything that maps observations to (actions (B, N), claim scores (B, N, O) or None)."""

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]: ...


@dataclass(frozen=True, eq=False)
class Turn:
    """One step as it was played: the step index, what the actor chose, what the world did."""
    t: int
    actions: np.ndarray
    claims: np.ndarray | None
    result: StepResult


OnStep = Callable[[World, Turn], None]


def play(world: World, actor: Actor, on_step: OnStep | None = None) -> World:
    """Step `world` with `actor` from its current step to its horizon; returns `world`.

    `on_step(world, turn)` runs after every step (recording, rendering, progress).
    """
    while world.t < world.horizon:
        t = world.t
        actions, claims = actor.act(world.obs)
        result = world.step(actions, claims)
        if on_step is not None:
            on_step(world, Turn(t, actions, claims, result))
    return world
