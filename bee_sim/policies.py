"""Reference policies (`random` and the `greedy` heuristic, the baselines of every table) and
the registry that finds every other policy.

A policy maps a batch of local observations (`bee_sim.core.Observation`, any B and N) to an
action per bee and, optionally, orphan-claim scores. It reads each bee's own slice only, so
the same policy runs in process, in the batched env, and inside one ROS 2 agent process.

Policies that live above the world library (the learned ones of bee_agents, or a user's own)
register as entry points of the group `bee_sim.policies`: a name and a factory
`factory(cfg, seed=0, checkpoint=None) -> Policy`, loaded only when that name is asked for (so
greedy never imports torch). setup.py declares the project's own.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from importlib.metadata import EntryPoint, entry_points
from typing import Protocol

import numpy as np

from .config import Config
from .core import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, Observation
from .core.features import BeeFeature as Bee
from .core.features import FlowerFeature as Fl
from .core.harvest import not_to_pass_up, not_to_pass_up_at
from .core.reach import row_reaches, row_reaches_at, steps_until_reach, steps_until_reach_at

ENTRY_POINT_GROUP = "bee_sim.policies"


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
    when low; claim the orphans on its own trajectory, scored by how soon it passes them.

    One bee (B = N = 1, what an agent process decides each step) takes `_act_one`: the same
    actions and claim scores as the array form, in Python over the open slots and the listed
    orphans, because the array form's ~80 numpy calls on arrays of a few elements were most
    of an agent's CPU per step (issue 12). tests/test_policies.py checks the two agree."""

    name = "greedy"

    def __init__(self, cfg: Config, seed: int | None = None):
        self.cfg = cfg
        self.grid = cfg.env.grid
        # the thresholds as the array form compares them: float32, as the bees' features
        g = cfg.greedy
        self._offload_above = float(np.float32(g.offload_above))
        self._recharge_below = float(np.float32(g.recharge_below))

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        if obs.bee.shape[0] * obs.bee.shape[1] == 1:
            return self._act_one(obs)
        return self._act_array(obs)

    # ------------------------------------------------------------------ any batch

    def _act_array(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        g = self.cfg.greedy
        bee, tasks = obs.bee, obs.tasks
        energy, load, now = bee[..., Bee.ENERGY], bee[..., Bee.LOAD], bee[..., Bee.TIME]
        t_min, t_max = tasks[..., Fl.T_MIN], tasks[..., Fl.T_MAX]
        open_ = obs.action_mask[..., HARVEST:] > 0
        worth = open_ & not_to_pass_up(now[..., None], t_min, t_max, tasks[..., Fl.HARD] > 0.5,
                                       self.cfg.flowers)
        # earliest deadline first, then highest priority, then lowest slot
        key = np.where(worth, t_max - 1e-3 * tasks[..., Fl.PRIORITY], np.inf)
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
        row = np.rint(bee[..., Bee.Y] * g1).astype(np.int64)[..., None]
        col = np.rint(bee[..., Bee.X] * g1).astype(np.int64)[..., None]
        f_row = np.rint(orph[..., Fl.Y] * g1).astype(np.int64)
        f_col = np.rint(orph[..., Fl.X] * g1).astype(np.int64)
        alive = bee[..., Bee.TERMINATED] == 0
        room = obs.task_mask.sum(axis=-1) < obs.task_mask.shape[-1]
        still_useful = (orph[..., Fl.HARD] == 0) | (now[..., None] <= orph[..., Fl.T_MAX])
        want = ((obs.orphan_mask > 0) & row_reaches(row, f_row) & still_useful
                & (alive & room)[..., None])
        ahead = steps_until_reach(row, col, f_row, f_col, self.grid)
        score = 0.5 + 0.5 * np.exp(-np.maximum(ahead, 0) / 5.0)  # s_path of sec. 4.8
        return np.where(want, score, 0.0)

    # ------------------------------------------------------------------ one bee

    def _act_one(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        """`_act_array` for one bee. Python floats hold the float32 features exactly; what
        the array form computes in float32 (the deadline key) is computed in float32."""
        bee = obs.bee[0, 0].tolist()
        now = bee[Bee.TIME]
        action, best = DO_NOTHING, None
        slots = np.flatnonzero(obs.action_mask[0, 0, HARVEST:] > 0)
        if slots.size:
            late = self.cfg.flowers.soft_late_yield
            for j, f in zip(slots.tolist(), obs.tasks[0, 0, slots].tolist(), strict=True):
                if not_to_pass_up_at(now, f[Fl.T_MIN], f[Fl.T_MAX], f[Fl.HARD] > 0.5, late):
                    key = np.float32(f[Fl.T_MAX]) - _MILLI * np.float32(f[Fl.PRIORITY])
                    if best is None or key < best:
                        action, best = HARVEST + j, key
        if bee[Bee.LOAD] >= self._offload_above:
            action = GROOM_OFFLOAD
        if bee[Bee.ENERGY] < self._recharge_below:
            action = GROOM_RECHARGE
        return np.full((1, 1), action, np.int64), self._claims_one(obs, bee)

    def _claims_one(self, obs: Observation, bee: list[float]) -> np.ndarray | None:
        mask = obs.orphan_mask[0, 0]
        if not mask.any():
            return None
        listed = np.flatnonzero(mask > 0)
        claims = np.zeros(obs.orphan_mask.shape, np.float64)
        task_mask = obs.task_mask[0, 0]
        if bee[Bee.TERMINATED] != 0 or task_mask.sum() >= task_mask.shape[0]:
            return claims  # failed, or no free slot: it wants none
        g1, now = self.grid - 1, bee[Bee.TIME]
        row, col = np.rint(obs.bee[0, 0, _BEE_YX] * g1).astype(np.int64).tolist()
        orph = obs.orphans[0, 0, listed]
        cells = np.rint(orph[:, _FLOWER_YX] * g1).astype(np.int64).tolist()
        wanted, exponents = [], []
        for o, (f_row, f_col), hard, t_max in zip(listed.tolist(), cells,
                                                  orph[:, Fl.HARD].tolist(),
                                                  orph[:, Fl.T_MAX].tolist(), strict=True):
            still_useful = hard == 0 or now <= t_max
            if row_reaches_at(row, f_row) and still_useful:
                ahead = steps_until_reach_at(row, col, f_row, f_col, self.grid)
                wanted.append(o)
                exponents.append(-max(ahead, 0) / 5.0)
        if wanted:  # np.exp, as the array form: the same float64 bits
            claims[0, 0, wanted] = 0.5 + 0.5 * np.exp(np.array(exponents))
        return claims


_MILLI = np.float32(1e-3)   # the array form's `1e-3 * priority`, in float32 (NEP 50)
_BEE_YX, _FLOWER_YX = [Bee.Y, Bee.X], [Fl.Y, Fl.X]


BUILTIN: dict[str, Callable[..., Policy]] = {"random": RandomPolicy, "greedy": GreedyPolicy}


@cache
def _registered() -> dict[str, EntryPoint]:
    """The policies installed packages register (first registration of a name wins)."""
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in BUILTIN:
            found.setdefault(ep.name, ep)
    return found


def policy_names() -> tuple[str, ...]:
    """Every policy make_policy can build: the reference ones, then the registered ones."""
    return (*BUILTIN, *sorted(_registered()))


def takes_checkpoint(name: str) -> bool:
    """A registered policy reads weights (`--checkpoint`); the reference ones do not."""
    return name in _registered()


def make_policy(name: str, cfg: Config, seed: int | None = 0,
                checkpoint: str | None = None) -> Policy:
    """A policy by name; `checkpoint` is the weights file of a registered (learned) one."""
    if name in BUILTIN:
        if checkpoint is not None:
            learned = ", ".join(sorted(_registered())) or "none installed"
            raise ValueError(f"--checkpoint applies to the learned policies ({learned}), "
                             f"not {name!r}")
        return BUILTIN[name](cfg, seed)
    ep = _registered().get(name)
    if ep is None:
        hint = "" if _registered() else (
            "; learned policies register through the package's entry points: build the "
            "workspace (colcon build) or `pip install -e .`")
        raise ValueError(f"unknown policy {name!r}: expected one of "
                         f"{', '.join(policy_names())}{hint}")
    try:
        factory: Callable[..., Policy] = ep.load()
    except ModuleNotFoundError as exc:
        raise ValueError(f"policy {name!r} needs the package {exc.name!r}, which is not "
                         f"installed (the learned policies: pip install 'bee_sim[learners]')"
                         ) from None
    return factory(cfg, seed, checkpoint=checkpoint)
