"""The best pollen of a tiny scenario by trying everything: the check on the MILP oracle.

Every joint action the rules allow and every way the orphan claims can settle is played in
the world core itself (`World.take` branches a state into copies, one per choice), step by
step from t = 0. States that agree on everything the future depends on (energy, load,
whether each bee is active, which flowers are harvested and who holds each one) are merged,
keeping the most pollen stored so far, so the search is a dynamic program over the world's
own states rather than a tree. An action the rules do not allow is done as DO_NOTHING, so
enumerating the allowed ones covers every outcome. The result is the exact optimum of the
world, with the failures at their pre-sampled steps: what the oracle MILP must equal.

Exponential in the bees and the orphans; meant for worlds of a few bees, flowers and steps.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..core.scenario import Scenario
from ..core.world import World


class SearchTooLargeError(RuntimeError):
    """The search would hold more states than allowed."""


@dataclass(frozen=True)
class SearchResult:
    pollen: float          # the most pollen any play stores
    states: int            # distinct states visited, summed over steps
    branches: int          # (state, joint action, claim outcome) triples stepped


def best_pollen(cfg: Config, scenario: Scenario, max_branches: int = 2_000_000) -> SearchResult:
    """The exact optimum of `scenario` under `cfg` by exhaustive search (see the module)."""
    world = World(cfg, [scenario])
    states = branches = 1
    while world.t < world.horizon:
        rows, actions, claims = _choices(world)
        branches += len(rows)
        if branches > max_branches:
            raise SearchTooLargeError(f"more than {max_branches} branches by step {world.t}")
        child = world.take(rows)
        child.step(actions, claims)
        world = child.take(_best_of_each_state(child))
        states += world.B
    return SearchResult(pollen=float(world.stats["pollen"].max()), states=states,
                        branches=branches)


def _choices(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (state row, joint action, claim outcome) of this step, as arrays to step."""
    obs, N, O = world.obs, world.N, world.O
    rows: list[int] = []
    acts: list[tuple[int, ...]] = []
    claim_rows: list[np.ndarray] = []
    for b in range(world.B):
        per_bee = [np.flatnonzero(obs.action_mask[b, i]).tolist() for i in range(N)]
        listed = np.flatnonzero(obs.orphan_mask[b, 0])
        active = np.flatnonzero(world.alive[b])
        # each listed orphan is claimed by one active bee, or by none
        outcomes = list(itertools.product([-1, *active.tolist()], repeat=len(listed)))
        for joint in itertools.product(*per_bee):
            for outcome in outcomes:
                c = np.zeros((N, O))
                for o, bee in zip(listed, outcome, strict=True):
                    if bee >= 0:
                        c[bee, o] = 1.0
                rows.append(b)
                acts.append(joint)
                claim_rows.append(c)
    return (np.array(rows, dtype=np.int64), np.array(acts, dtype=np.int64).reshape(-1, N),
            np.stack(claim_rows))


def _best_of_each_state(world: World) -> np.ndarray:
    """One row per distinct state: the one with the most pollen stored so far."""
    alive = world.alive
    key = np.concatenate([
        np.where(alive, world.energy, -1),
        np.where(alive, world.load, -1.0).view(np.int64),
        alive.astype(np.int64), world.harvested.astype(np.int64), world.owner], axis=1)
    _, group = np.unique(key, axis=0, return_inverse=True)
    group = group.reshape(-1)
    order = np.lexsort((-world.stats["pollen"], group))
    first = np.ones(len(order), dtype=bool)
    first[1:] = group[order][1:] != group[order][:-1]
    return order[first]
