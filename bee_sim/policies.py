"""Reference policies: `random` and the `greedy` heuristic, the baselines of every table.

A policy maps a batch of local observations (`bee_sim.core.Observation`, any B and N) to an
action per bee and, optionally, orphan-claim scores. It reads each bee's own slice only, so
the same policy runs in process, in the batched env, and inside one ROS 2 agent process.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from .config import Config
from .core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, Observation
from .core.harvest import not_to_pass_up
from .core.reach import row_reaches, steps_until_reach
from .core.world import BEE_FEATURES, FLOWER_FEATURES

_BEE = {name: i for i, name in enumerate(BEE_FEATURES)}
_FL = {name: i for i, name in enumerate(FLOWER_FEATURES)}


class Policy(Protocol):
    name: str

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        """-> actions (B, N) int64, claim scores (B, N, O) in [0, 1] or None."""


class RandomPolicy:
    """Uniform over the actions the rules allow now; uniform claim scores."""

    name = "random"

    def __init__(self, cfg: Config, seed: int | None = 0):
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        keys = self.rng.random(obs.action_mask.shape)
        actions = np.where(obs.action_mask > 0, keys, -1.0).argmax(axis=-1)
        claims = self.rng.random(obs.orphan_mask.shape) * obs.orphan_mask
        return actions.astype(np.int64), claims


class GreedyPolicy:
    """Earliest-deadline, highest-priority task in reach; offload before overflow; recharge
    when low; claim the orphans on its own trajectory, scored by how soon it passes them."""

    name = "greedy"

    def __init__(self, cfg: Config, seed: int | None = None):
        self.cfg = cfg
        self.grid = cfg.env.grid

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        g = self.cfg.greedy
        bee, tasks = obs.bee, obs.tasks
        energy, load, now = bee[..., _BEE["energy"]], bee[..., _BEE["load"]], bee[..., _BEE["time"]]
        t_min, t_max = tasks[..., _FL["t_min"]], tasks[..., _FL["t_max"]]
        open_ = obs.action_mask[..., HARVEST:] > 0
        worth = open_ & not_to_pass_up(now[..., None], t_min, t_max, tasks[..., _FL["hard"]] > 0.5,
                                       self.cfg.flowers)
        # earliest deadline first, then highest priority, then lowest slot
        key = np.where(worth, t_max - 1e-3 * tasks[..., _FL["priority"]], np.inf)
        best = key.argmin(axis=-1)
        actions = np.where(worth.any(axis=-1), HARVEST + best, DO_NOTHING)
        actions = np.where(load >= g.offload_above, GROOM_OFFLOAD, actions)
        actions = np.where(energy < g.recharge_below, GROOM_RECHARGE, actions)
        return actions.astype(np.int64), self._claims(obs, now)

    def _claims(self, obs: Observation, now: np.ndarray) -> np.ndarray | None:
        if not obs.orphan_mask.any():
            return None
        g1 = self.grid - 1
        bee, orph = obs.bee, obs.orphans
        row = np.rint(bee[..., _BEE["y"]] * g1).astype(np.int64)[..., None]
        col = np.rint(bee[..., _BEE["x"]] * g1).astype(np.int64)[..., None]
        f_row = np.rint(orph[..., _FL["y"]] * g1).astype(np.int64)
        f_col = np.rint(orph[..., _FL["x"]] * g1).astype(np.int64)
        alive = bee[..., _BEE["terminated"]] == 0
        room = obs.task_mask.sum(axis=-1) < obs.task_mask.shape[-1]
        still_useful = (orph[..., _FL["hard"]] == 0) | (now[..., None] <= orph[..., _FL["t_max"]])
        want = ((obs.orphan_mask > 0) & row_reaches(row, f_row) & still_useful
                & (alive & room)[..., None])
        ahead = steps_until_reach(row, col, f_row, f_col, self.grid)
        score = 0.5 + 0.5 * np.exp(-np.maximum(ahead, 0) / 5.0)  # s_path of sec. 4.8
        return np.where(want, score, 0.0)


def _learned(algo: str) -> Callable[..., Policy]:
    """The learned policies (bee_agents), imported only when asked for: torch is not loaded
    for random or greedy. They read checkpoints/<algo>.pt unless given a checkpoint path."""
    def factory(cfg: Config, seed: int | None = 0, checkpoint: str | None = None) -> Policy:
        from bee_agents.policy import make_learned
        return make_learned(algo, cfg, seed, checkpoint=checkpoint)
    return factory


POLICIES: dict[str, Callable[..., Policy]] = {"random": RandomPolicy, "greedy": GreedyPolicy,
                                              "ddqn": _learned("ddqn"), "pg": _learned("pg")}
LEARNED = ("ddqn", "pg")


def make_policy(name: str, cfg: Config, seed: int | None = 0,
                checkpoint: str | None = None) -> Policy:
    """A policy by name; `checkpoint` is the weights file of a learned one (ddqn, pg)."""
    try:
        factory = POLICIES[name]
    except KeyError:
        raise ValueError(f"unknown policy {name!r}: expected one of "
                         f"{', '.join(sorted(POLICIES))}") from None
    if checkpoint is not None:
        if name not in LEARNED:
            raise ValueError(f"--checkpoint applies to the learned policies "
                             f"({', '.join(LEARNED)}), not {name!r}")
        return factory(cfg, seed, checkpoint=checkpoint)
    return factory(cfg, seed)
