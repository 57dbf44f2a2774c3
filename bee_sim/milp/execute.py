"""Play a MILP plan in the world core, as a policy would, and report what the world gave.

`PlanPolicy` turns the planned (bee, step) actions into the world's actions: a harvest names
a flower, so it is mapped to the slot that holds the flower in the bee's observation
(`obs.task_ids`). For an oracle plan it also claims, at the first step an orphan is listed,
each orphan the plan harvests, for the bee that will harvest it; orphans the plan leaves are
claimed too, by the bee with the most free slots, so they cannot crowd the shared orphan list
(`env.max_orphans`). A static plan sends no claims and simply cannot act for a failed bee:
the world ignores the actions of bees that are no longer active.

`execute` plays the whole episode and returns the world's `Score` and what went off-plan.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..core.actions import DO_NOTHING, HARVEST
from ..core.features import BeeFeature
from ..core.play import play
from ..core.scenario import NO_FAILURE, Scenario
from ..core.score import Score
from ..core.world import Observation, World
from .candidates import ORACLE
from .solve import Plan


class PlanPolicy:
    """A policy that plays `plan` step by step (batch of one scenario)."""

    name = "milp-plan"

    def __init__(self, plan: Plan, max_tasks: int, retask: bool | None = None):
        self.plan = plan
        self.max_tasks = max_tasks
        self.retask = plan.variant == ORACLE if retask is None else retask
        # adoptions each bee still has to make, so unplanned orphans leave it room
        self._reserved = np.bincount(np.array(list(plan.adopter.values()), dtype=np.int64),
                                     minlength=plan.kind.shape[1])
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self.t = 0
        self.off_plan: list[tuple[int, int, int]] = []   # (step, bee, flower) not in a slot
        self._claimed: set[int] = set()

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        t, plan = self.t, self.plan
        self.t += 1
        N = plan.kind.shape[1]
        actions = np.full((1, N), DO_NOTHING, dtype=np.int64)
        if t >= plan.kind.shape[0]:
            return actions, None
        for i in range(N):
            kind = plan.kind[t, i]
            if kind != HARVEST:
                actions[0, i] = kind
                continue
            j = plan.flower[t, i]
            slot = np.flatnonzero(obs.task_ids[0, i] == j)
            if slot.size:
                actions[0, i] = HARVEST + slot[0]
            else:
                self.off_plan.append((t, i, int(j)))
        return actions, self._claims(obs) if self.retask else None

    def _claims(self, obs: Observation) -> np.ndarray | None:
        ids = obs.orphan_ids[0]
        if not (ids >= 0).any():
            return None
        claims = np.zeros((1, obs.task_ids.shape[1], len(ids)))
        alive = obs.bee[0, :, BeeFeature.TERMINATED] == 0
        free = self.max_tasks - obs.task_mask[0].sum(axis=1) - self._reserved
        for o, j in enumerate(ids):
            if j < 0:
                continue
            bee = self.plan.adopter.get(int(j))
            if bee is None:
                room = np.where(alive, free, -1)
                if room.max() <= 0:
                    continue
                bee = int(room.argmax())
                free[bee] -= 1
            elif int(j) not in self._claimed:
                self._claimed.add(int(j))
                self._reserved[bee] -= 1
            claims[0, bee, o] = 1.0
        return claims


@dataclass(frozen=True)
class Execution:
    score: Score
    off_plan: int                 # planned harvests whose flower was not in the bee's task set
    adopted_as_planned: bool      # every orphan the plan harvests went to its planned bee


def without_failures(scenario: Scenario) -> Scenario:
    """The same scenario with no pre-sampled failures (the paper's MILP setting)."""
    return dataclasses.replace(scenario, fail_step=np.full(scenario.n_bees, NO_FAILURE,
                                                           dtype=np.int64))


def execute(cfg: Config, scenario: Scenario, plan: Plan, failures: bool,
            retask: bool | None = None) -> Execution:
    """Play `plan` on `scenario` (with its failures, or none) and return the world's score."""
    scen = scenario if failures else without_failures(scenario)
    policy = PlanPolicy(plan, cfg.env.max_tasks, retask=retask)
    world = play(World(cfg, [scen]), policy)
    as_planned = all(int(world.owner[0, j]) == b for j, b in plan.adopter.items())
    return Execution(score=world.score(0), off_plan=len(policy.off_plan),
                     adopted_as_planned=as_planned or not policy.retask)
