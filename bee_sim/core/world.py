"""The rules of the bee-foraging world, written once, for B scenarios stepped together.

`World` holds B scenarios of the same shape (grid, bees, flowers) as arrays with a leading
batch axis and applies one timestep to all of them; each scenario keeps its own step and
horizon, so a batch can hold mixed horizons and reset its rows one by one. The loops over
bees and slots are compiled (kernels.py). The single environment is the same code with
B = 1, so the PettingZoo env, the batched env, the ROS 2 world node, the MILP check and the
renderer all see one set of rules. docs/rules.md explains each rule and where the paper left
it open.

Order of one step t (the bees act at their step-t positions, then move):
  1. each active bee's action is checked; an action the rules do not allow now (a harvest
     that gives no pollen, an offload with nothing to offload, an action that would leave
     the bee too little energy to recharge) counts as invalid and is done as DO_NOTHING, or
     as a recharge where the bee cannot afford to idle;
  2. every action pays its energy; harvests, offloads and recharges take effect; rewards;
  3. (no bee can run out of energy: a bee always keeps the energy for a recharge);
  4. orphan claims are resolved: the highest score wins, ties to the lower bee id;
  5. active bees advance one column (wrapping); t <- t + 1;
  6. bees whose pre-sampled failure step is the new t fail (cause "stochastic");
  7. the new observation is built.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..config import Config
from . import kernels
from .actions import n_actions
from .claims import NO_WINNER, resolve_claims
from .features import BEE_FEATURES, FLOWER_FEATURES, FlowerFeature
from .reach import in_reach
from .scenario import Scenario
from .score import Score
from .views import flower_static, urgency

_T_MAX = FlowerFeature.T_MAX

# CAUSE_ENERGY no longer happens (a bee keeps the energy to recharge); older recordings hold it
CAUSE_NONE, CAUSE_STOCHASTIC, CAUSE_ENERGY, CAUSE_LOST = 0, 1, 2, 3
CAUSES = ("none", "stochastic", "energy", "lost")

STATS = kernels.STATS  # a scenario's counters, `World.stats`


def state_size(n_bees: int, n_flowers: int) -> int:
    """Length of `World.state()`: every bee's features, then per flower its features and an
    orphan flag; a function of the config alone, for a state space built before any world."""
    return n_bees * len(BEE_FEATURES) + n_flowers * (len(FLOWER_FEATURES) + 1)


@dataclass(eq=False)
class Observation:
    """Every bee's local observation (eq. 1, Table 3), for all B scenarios.

    A bee sees only itself, the time, its own task set and the shared orphan list. Rows of
    the slot arrays beyond the mask are zero. `task_ids` / `orphan_ids` name the flower in
    each slot (-1 when empty) for the layers that address flowers by id.
    """
    bee: np.ndarray          # (B, N, 7) float32, BEE_FEATURES
    tasks: np.ndarray        # (B, N, K, 9) float32, FLOWER_FEATURES
    task_mask: np.ndarray    # (B, N, K) int8
    orphans: np.ndarray      # (B, N, O, 9) float32, FLOWER_FEATURES (in_reach is per bee)
    orphan_mask: np.ndarray  # (B, N, O) int8
    action_mask: np.ndarray  # (B, N, 3 + K) int8, the actions the rules allow now
    task_ids: np.ndarray     # (B, N, K) int64
    orphan_ids: np.ndarray   # (B, O) int64


@dataclass(eq=False)
class StepResult:
    reward: np.ndarray       # (B, N) float64, eq. 11 (0 for bees that were not active)
    acted: np.ndarray        # (B, N) bool, the bees that were active this step
    failed: np.ndarray       # (B, N) bool, bees that failed during this step
    invalid: np.ndarray      # (B, N) bool, actions done as DO_NOTHING because not allowed
    adopted: np.ndarray      # (B, N) int64, orphans each bee adopted this step
    done: bool               # every scenario has reached its horizon
    ended: np.ndarray        # (B,) bool, the scenarios that have reached their horizon


@dataclass(eq=False)
class PendingStep:
    """A step between `begin_step` and `end_step`."""
    reward: np.ndarray
    acted: np.ndarray
    invalid: np.ndarray


class World:
    """B scenarios under one config, stepped together; each keeps its own step and horizon."""

    def __init__(self, cfg: Config, scenarios: Sequence[Scenario]):
        if not scenarios:
            raise ValueError("World needs at least one scenario")
        kernels.compile_kernels()
        first = scenarios[0]
        for s in scenarios:
            if (s.grid, s.n_bees, s.n_flowers) != (first.grid, first.n_bees, first.n_flowers):
                raise ValueError("a batch needs scenarios of one shape (grid, bees, flowers)")
        self.cfg = cfg
        self.scenarios = list(scenarios)
        self.B, self.N, self.M = len(scenarios), first.n_bees, first.n_flowers
        self.grid = first.grid
        self.K, self.O = cfg.env.max_tasks, cfg.env.max_orphans
        self.n_actions = n_actions(self.K)
        self.horizons = np.array([s.horizon for s in scenarios], dtype=np.int64)
        def stack(name: str) -> np.ndarray:
            return np.stack([getattr(s, name) for s in scenarios])
        self.flower_row, self.flower_col = stack("flower_row"), stack("flower_col")
        self.pollen, self.priority = stack("pollen"), stack("priority")
        self.t_min, self.t_max, self.hard = stack("t_min"), stack("t_max"), stack("hard")
        self.bee_row, self.fail_step = stack("bee_row"), stack("fail_step")
        self._bee_col0, self._owner0 = stack("bee_col"), stack("owner")
        self._priority_level = np.searchsorted(np.asarray(cfg.flowers.priorities),
                                               self.priority)
        self._b = np.arange(self.B)[:, None]           # batch index, broadcasts over (B, N)
        self._bn = np.arange(self.N)[None, :]          # bee index
        b, rw = cfg.bee, cfg.reward
        g1 = max(self.grid - 1, 1)
        # the scales of the bee features; the time's is each row's horizon
        self._bee_scale = np.array([g1, g1, b.capacity, 1, b.energy_max, 1,
                                    cfg.env.steps_left_scale], float)
        self._cost = np.array([b.cost.do_nothing, b.cost.offload, b.cost.recharge,
                               b.cost.harvest], dtype=np.int64)
        # energy a bee may spend on an action other than a recharge: it keeps the energy to
        # recharge, so it never runs out (docs/rules.md, energy)
        self._spend_above = b.energy_min + b.cost.recharge
        self._reward_terms = np.array([rw.harvest, rw.groom, rw.do_nothing, rw.missed_harvest,
                                       rw.missed_offload, rw.missed_recharge, rw.hard_deadline,
                                       rw.useful_offload_above, rw.useful_recharge_below,
                                       rw.low_energy_below], dtype=np.float64)
        self._act_scalars = (b.energy_max, float(b.capacity), float(cfg.flowers.soft_early_yield),
                             float(cfg.flowers.soft_late_yield))
        self._pay_lost_pollen = bool(rw.pay_lost_pollen)
        self._mask_pays = cfg.env.action_mask == "pays"
        co = rw.cooperation
        self._cooperation = np.array([co.low, co.alt, co.same, co.none], dtype=np.float64)
        # Static flower features, per flower; gathered into slots at reset and on adoption.
        self._flower_static = flower_static(self.flower_row, self.flower_col, self.t_min,
                                            self.t_max, self.priority, self.hard, self.grid,
                                            self.horizons[:, None])
        self.reset()

    # ------------------------------------------------------------------ time

    @property
    def t(self) -> int:
        """The step every scenario is at (a batch reset row by row has no one step)."""
        if (self.steps != self.steps[0]).any():
            raise ValueError("the scenarios of this batch are at different steps: "
                             "read world.steps")
        return int(self.steps[0])

    @property
    def horizon(self) -> int:
        """The horizon T of every scenario (a batch of mixed horizons has no one T)."""
        if (self.horizons != self.horizons[0]).any():
            raise ValueError("the scenarios of this batch have different horizons: "
                             "read world.horizons")
        return int(self.horizons[0])

    @property
    def ended(self) -> np.ndarray:
        """(B,) True for scenarios whose episode has reached its horizon."""
        return self.steps >= self.horizons

    # ------------------------------------------------------------------ state

    def reset(self) -> Observation:
        B, N, M, K = self.B, self.N, self.M, self.K
        self.steps = np.zeros(B, dtype=np.int64)
        self.bee_col = self._bee_col0.copy()
        self.energy = np.full((B, N), self.cfg.bee.energy_max, dtype=np.int64)
        self.load = np.zeros((B, N))
        self.alive = np.ones((B, N), dtype=bool)
        self.cause = np.zeros((B, N), dtype=np.int64)
        self.failed_at = np.full((B, N), -1, dtype=np.int64)
        self.harvested = np.zeros((B, M), dtype=bool)
        self.harvested_at = np.full((B, M), -1, dtype=np.int64)
        self.owner = self._owner0.copy()
        self.adopted = np.zeros((B, M), dtype=bool)
        # Task slots: the initial task set in flower-id order; adoptions append.
        self.task_ids = np.full((B, N, K), -1, dtype=np.int64)
        held = self.owner[..., None] == np.arange(N)                       # (B, M, N)
        self.n_tasks = held.sum(axis=1)
        if (self.n_tasks > K).any():
            bi, i = np.argwhere(self.n_tasks > K)[0]
            raise ValueError(f"scenario {self.scenarios[bi].seed}: bee {i} holds more than "
                             f"env.max_tasks={K} flowers; raise env.max_tasks")
        slot = np.take_along_axis(np.cumsum(held, axis=1), self.owner[..., None], 2)[..., 0] - 1
        self._init_slots()
        self._put_slots(np.repeat(np.arange(B), M), self.owner.ravel(), slot.ravel(),
                        np.tile(np.arange(M), B))
        self._stats = np.zeros((len(STATS), B))
        self.stats = dict(zip(STATS, self._stats, strict=True))   # views of its rows
        self.priority_harvested = np.zeros((B, len(self.cfg.flowers.priorities)))
        self._pending = False
        self._over = False         # some scenario has reached its horizon
        self._any_orphans = False  # skip the orphan list while no scenario has one
        self._fail(self.alive & (self.fail_step == 0), CAUSE_STOCHASTIC)
        self.obs = self._observe()
        return self.obs

    def _init_slots(self) -> None:
        """Per-slot copies of the static flower data, so a step gathers from (B, N, K) only."""
        B, N, K = self.B, self.N, self.K
        self._slot_filled = np.zeros((B, N, K), dtype=bool)
        self._slot_static = np.zeros((B, N, K, len(FLOWER_FEATURES)), np.float32)
        self._slot_t_min = np.zeros((B, N, K), dtype=np.int64)
        self._slot_t_max = np.full((B, N, K), -1, dtype=np.int64)   # empty: never in window
        self._slot_hard = np.zeros((B, N, K), dtype=bool)
        self._slot_harvested = np.zeros((B, N, K), dtype=bool)
        self._slot_pollen = np.zeros((B, N, K))
        # in reach of slot k when the bee is at column c: (B, N, grid, K), from in_reach
        self._slot_reach_at = np.zeros((B, N, self.grid, K), dtype=bool)
        # what the last observation found: reach and yield per slot
        self._slot_reach = np.zeros((B, N, K), dtype=bool)
        self._slot_gives = np.zeros((B, N, K), dtype=bool)
        self._harvestable_now = np.zeros((B, N), dtype=bool)

    def _put_slots(self, b: np.ndarray, i: np.ndarray, k: np.ndarray, j: np.ndarray) -> None:
        """Put flower j[e] into slot k[e] of bee i[e] in scenario b[e]."""
        self.task_ids[b, i, k] = j
        self._slot_filled[b, i, k] = True
        self._slot_static[b, i, k] = self._flower_static[b, j]
        self._slot_t_min[b, i, k] = self.t_min[b, j]
        self._slot_t_max[b, i, k] = self.t_max[b, j]
        self._slot_hard[b, i, k] = self.hard[b, j]
        self._slot_harvested[b, i, k] = self.harvested[b, j]
        self._slot_pollen[b, i, k] = self.pollen[b, j]
        cols = np.arange(self.grid)[None, :]
        self._slot_reach_at[b, i, :, k] = in_reach(self.bee_row[b, i][:, None], cols,
                                                   self.flower_row[b, j][:, None],
                                                   self.flower_col[b, j][:, None], self.grid)

    def _fail(self, which: np.ndarray, cause: int) -> None:
        """Mark bees failed; their unharvested tasks become orphans."""
        if not which.any():
            return
        self.alive &= ~which
        self.cause[which] = cause
        self.failed_at[which] = np.broadcast_to(self.steps[:, None], which.shape)[which]
        lost = which[self._b, self.owner] & ~self.harvested
        self.stats["orphans"] += lost.sum(axis=1)
        self._any_orphans = self._any_orphans or bool(lost.any())

    # every array with a leading batch axis: the scenarios' data, then the state of a step
    _BATCHED = ("flower_row", "flower_col", "pollen", "priority", "t_min", "t_max", "hard",
                "bee_row", "fail_step", "_bee_col0", "_owner0", "_priority_level",
                "_flower_static", "horizons", "steps", "bee_col", "energy", "load", "alive",
                "cause", "failed_at", "harvested", "harvested_at", "owner", "adopted",
                "task_ids", "n_tasks", "_slot_filled", "_slot_static", "_slot_t_min",
                "_slot_t_max", "_slot_hard", "_slot_harvested", "_slot_pollen", "_slot_reach_at",
                "_slot_reach", "_slot_gives", "_harvestable_now",
                "priority_harvested")

    def take(self, rows: Sequence[int] | np.ndarray) -> World:
        """A world of the given batch rows, each in its current state (rows may repeat).

        A search branches from a state by stepping copies of it with different actions; a
        batched env resets some rows and keeps the others. Between steps only.
        """
        if self._pending:
            raise RuntimeError("take() between begin_step and end_step")
        rows = np.asarray(rows, dtype=np.int64)
        out = object.__new__(World)
        out.__dict__.update(self.__dict__)
        for name in self._BATCHED:
            setattr(out, name, getattr(self, name)[rows].copy())
        out.scenarios = [self.scenarios[r] for r in rows]
        out.B = len(rows)
        out._b = np.arange(out.B)[:, None]
        out._stats = self._stats[:, rows].copy()
        out.stats = dict(zip(STATS, out._stats, strict=True))
        out.obs = Observation(**{f: getattr(self.obs, f)[rows].copy()
                                 for f in Observation.__dataclass_fields__})
        out._any_orphans = bool(out.orphan_flags().any())
        out._over = bool(out.ended.any())
        return out

    def reset_rows(self, rows: Sequence[int] | np.ndarray, scenarios: Sequence[Scenario]) -> None:
        """Start new episodes in some rows, on the given scenarios (of this batch's shape);
        the other rows go on. Their first observation is written into `obs` in place: call
        it before `obs` is handed on (the batched env's auto-reset does). Between steps only.
        """
        if self._pending:
            raise RuntimeError("reset_rows() between begin_step and end_step")
        rows = np.asarray(rows, dtype=np.int64)
        if len(rows) != len(scenarios):
            raise ValueError(f"{len(rows)} rows for {len(scenarios)} scenarios")
        if len(rows) == 0:
            return
        fresh = World(self.cfg, scenarios)
        if (fresh.grid, fresh.N, fresh.M) != (self.grid, self.N, self.M):
            raise ValueError("a batch needs scenarios of one shape (grid, bees, flowers)")
        for name in self._BATCHED:
            getattr(self, name)[rows] = getattr(fresh, name)
        for r, s in zip(rows.tolist(), scenarios, strict=True):
            self.scenarios[r] = s
        self._stats[:, rows] = fresh._stats
        for f in Observation.__dataclass_fields__:
            getattr(self.obs, f)[rows] = getattr(fresh.obs, f)
        self._any_orphans = bool(self.orphan_flags().any())
        self._over = bool(self.ended.any())

    def orphan_flags(self) -> np.ndarray:
        """(B, M) True for orphans: unharvested flowers whose owner has failed."""
        return ~self.harvested & ~self.alive[self._b, self.owner]

    # ------------------------------------------------------------------ step

    def step(self, actions: np.ndarray, claims: np.ndarray | None = None) -> StepResult:
        """Apply one timestep. `actions` (B, N) ints; `claims` (B, N, O) scores or None.
        Both are checked before anything changes."""
        if claims is not None:
            claims = _as_claims(claims, (self.B, self.N, self.O))
        if self._any_orphans or self._over or self._pending:
            return self._end_step(self.begin_step(actions), claims, None)
        # no orphan to settle: the whole step is one compiled call (kernels.step)
        B, N = self.B, self.N
        act = _as_actions(actions, (B, N))
        reward, invalid = np.empty((B, N)), np.empty((B, N), dtype=bool)
        failed, ended = np.empty((B, N), dtype=bool), np.empty(B, dtype=bool)
        acted = self.alive.copy()
        obs = self._new_observation()
        news = kernels.step(
            act, self.steps, self.horizons, self.alive, self.energy, self.load, self.n_actions,
            self.task_ids, self._slot_t_min, self._slot_t_max, self._slot_hard,
            self._slot_harvested, self._slot_pollen, self._slot_reach, self._slot_gives,
            self._harvestable_now, self._cost, self._spend_above, *self._act_scalars,
            self._reward_terms, self._pay_lost_pollen, self._cooperation, self.bee_row,
            self.flower_row, self.priority, self.harvested, self.harvested_at, self.adopted,
            self._priority_level, self.priority_harvested, self._stats, reward, invalid,
            self.bee_col, self.grid, self.fail_step, self.owner, self.cause, self.failed_at,
            CAUSE_STOCHASTIC, failed, ended,
            self._bee_scale, self._slot_filled, self._slot_static, self._slot_reach_at,
            self._mask_pays, obs.bee, obs.tasks, obs.action_mask,
            False, self._flower_static, self.flower_col, obs.orphan_ids, obs.orphans,
            obs.orphan_mask)
        self._any_orphans = bool(news & kernels.NEW_ORPHANS)
        self._over = bool(news & kernels.ENDED)
        self.obs = obs
        return StepResult(reward=reward, acted=acted, failed=failed, invalid=invalid,
                          adopted=np.zeros((B, N), dtype=np.int64),
                          done=self._over and bool(ended.all()), ended=ended)

    def begin_step(self, actions: np.ndarray) -> PendingStep:
        """Phases 1-3 of a step: actions, energy, rewards (the loops are kernels.act).

        A distributed world stops here to have the orphan claims settled elsewhere (by the
        retask node, with `resolve_claims`) and then calls `end_step` with the winners.
        """
        if self._over and self.ended.all():
            raise RuntimeError("the episode is over: call reset()")
        if self._pending:
            raise RuntimeError("begin_step called twice without end_step")
        B, N = self.B, self.N
        act = _as_actions(actions, (B, N))
        reward, invalid = np.empty((B, N)), np.empty((B, N), dtype=bool)
        # a scenario past its horizon waits for the rest of the batch: its bees do not act
        acted = self.alive & ~self.ended[:, None] if self._over else self.alive.copy()
        kernels.act(act, self.steps, self.horizons, self.alive, self.energy, self.load,
                    self.n_actions, self.task_ids, self._slot_t_min, self._slot_t_max,
                    self._slot_hard, self._slot_harvested, self._slot_pollen, self._slot_reach,
                    self._slot_gives, self._harvestable_now, self._cost, self._spend_above,
                    *self._act_scalars,
                    self._reward_terms, self._pay_lost_pollen, self._cooperation, self.bee_row,
                    self.flower_row, self.priority, self.harvested, self.harvested_at,
                    self.adopted, self._priority_level, self.priority_harvested, self._stats,
                    reward, invalid)
        # 3. energy failures: none; the mask keeps every bee the energy to recharge
        self._pending = True
        return PendingStep(reward=reward, acted=acted, invalid=invalid)

    def claim_context(self) -> tuple[np.ndarray, np.ndarray]:
        """(active (B, N), listed (B, O)): who may adopt and which orphan slots are open, as
        `resolve_claims` needs them, between `begin_step` and `end_step`."""
        return self.alive.copy(), self.obs.orphan_mask[:, 0, :] > 0

    def end_step(self, pending: PendingStep, claims: np.ndarray | None = None,
                 winners: np.ndarray | None = None) -> StepResult:
        """Phases 4-7: adopt orphans (from claims, or winners already resolved), move, observe.

        `winners` (B, O) is the bee per orphan slot of the observation or -1, as returned
        by `resolve_claims`; give `claims` or `winners`, not both.
        """
        if not self._pending:
            raise RuntimeError("end_step without begin_step")
        if claims is not None:
            claims = _as_claims(claims, (self.B, self.N, self.O))
        return self._end_step(pending, claims, winners)

    def _end_step(self, pending: PendingStep, claims: np.ndarray | None,
                  winners: np.ndarray | None) -> StepResult:
        B, N = self.B, self.N
        acted = pending.acted
        # 4. orphan claims ----------------------------------------------------
        adopted = np.zeros((B, N), dtype=np.int64)
        if claims is not None and self._any_orphans:
            winners = resolve_claims(claims, *self.claim_context(),
                                     self.cfg.retask.adopt_threshold)
        if winners is not None:
            winners = np.asarray(winners, dtype=np.int64)
            if self._over:  # nothing changes in a scenario past its horizon
                winners = np.where(self.ended[:, None], NO_WINNER, winners)
            adopted = self._adopt(winners)
        self._pending = False

        # 5. move, advance time; 6. scheduled failures ------------------------
        failed, ended = np.empty((B, N), dtype=bool), np.empty(B, dtype=bool)
        news = kernels.advance(self.alive, self.bee_col, self.grid, self.steps, self.horizons,
                               self.fail_step, self.owner, self.harvested, self.cause,
                               self.failed_at, CAUSE_STOCHASTIC, self._stats, failed, ended)
        self._any_orphans = self._any_orphans or bool(news & kernels.NEW_ORPHANS)
        self._over = bool(news & kernels.ENDED)

        # 7. observe ----------------------------------------------------------
        self.obs = self._observe()
        return StepResult(reward=pending.reward, acted=acted, failed=failed,
                          invalid=pending.invalid, adopted=adopted,
                          done=self._over and bool(ended.all()), ended=ended)

    def _adopt(self, winners: np.ndarray) -> np.ndarray:
        """Give each orphan slot with a winner to that bee; a full task set drops the claim."""
        B, N, O = self.B, self.N, self.O
        if winners.shape != (B, O):
            raise ValueError(f"winners have shape {winners.shape}, expected {(B, O)}")
        active, listed = self.claim_context()
        named = winners != NO_WINNER
        may = listed & (winners < N) & np.take_along_axis(active, np.clip(winners, 0, N - 1), 1)
        if (named & ~may).any() or (winners < NO_WINNER).any():
            raise ValueError("winners name a bee that may not adopt, or a slot with no orphan")
        adopted = np.zeros((B, N), dtype=np.int64)
        put: list[tuple[int, int, int, int]] = []
        for bi, o in zip(*np.nonzero(winners != NO_WINNER), strict=True):
            i, j = winners[bi, o], self.obs.orphan_ids[bi, o]
            if self.n_tasks[bi, i] >= self.K:
                self.stats["claims_rejected"][bi] += 1
                continue
            put.append((bi, i, self.n_tasks[bi, i], j))
            self.owner[bi, j] = i
            self.adopted[bi, j] = True
            self.n_tasks[bi, i] += 1
            adopted[bi, i] += 1
            self.stats["orphans_adopted"][bi] += 1
        if put:
            self._put_slots(*(np.array(col, dtype=np.int64) for col in zip(*put, strict=True)))
            self._any_orphans = bool(self.orphan_flags().any())
        return adopted

    def lose(self, index: int, bees: Sequence[int]) -> None:
        """Fail bees of scenario `index` between steps (cause "lost": their agent went silent)."""
        which = np.zeros((self.B, self.N), dtype=bool)
        which[index, list(bees)] = True
        self._fail(which & self.alive, CAUSE_LOST)
        self.obs = self._observe()

    # ------------------------------------------------------------------ observation

    def _observe(self) -> Observation:
        """Every bee's observation (the loops are kernels.observe and kernels.orphan_list)."""
        obs = self._new_observation()
        kernels.observe(self.steps, self.horizons, self.bee_col, self.bee_row, self.energy,
                        self.load, self.alive, self._bee_scale, self._slot_filled,
                        self._slot_static, self._slot_t_min, self._slot_t_max, self._slot_hard,
                        self._slot_harvested, self._slot_pollen, self._slot_reach_at,
                        self._cost, self._spend_above, *self._act_scalars[2:],
                        self._act_scalars[1], self._mask_pays, obs.bee, obs.tasks,
                        obs.action_mask, self._slot_reach, self._slot_gives,
                        self._harvestable_now)
        # shared orphan list: the first O orphans by flower id, built only where there are any
        if self._any_orphans:
            kernels.orphan_list(self.steps, self.horizons, self.harvested, self.owner,
                                self.alive, self._flower_static, self.flower_row,
                                self.flower_col, self.bee_row, self.bee_col, self.grid,
                                obs.orphan_ids, obs.orphans, obs.orphan_mask)
        return obs

    def _new_observation(self) -> Observation:
        """Fresh arrays for the next observation (no step writes into one it handed out):
        the task set as it is now, an empty orphan list, the rest to be filled."""
        B, N, K, O, F = self.B, self.N, self.K, self.O, len(FLOWER_FEATURES)
        return Observation(bee=np.empty((B, N, len(BEE_FEATURES)), np.float32),
                           tasks=np.empty((B, N, K, F), np.float32),
                           task_mask=self._slot_filled.view(np.int8).copy(),
                           orphans=np.zeros((B, N, O, F), np.float32),
                           orphan_mask=np.zeros((B, N, O), dtype=np.int8),
                           action_mask=np.empty((B, N, self.n_actions), np.int8),
                           task_ids=self.task_ids.copy(),
                           orphan_ids=np.full((B, O), -1, dtype=np.int64))

    # ------------------------------------------------------------------ global state

    @property
    def state_size(self) -> int:
        """Length of `state()` (`state_size(N, M)`)."""
        return state_size(self.N, self.M)

    def state(self) -> np.ndarray:
        """(B, state_size) float32 in [0, 1]: the whole world, for a centralised critic.

        Every bee's features (as its observation), then per flower its features with
        harvested, urgency now, in reach of its owner, and a last column: 1 for an orphan.
        """
        B, M = self.B, self.M
        flowers = np.empty((B, M, len(FLOWER_FEATURES) + 1), np.float32)
        flowers[..., :-1] = self._flower_static
        flowers[..., FlowerFeature.HARVESTED] = self.harvested
        flowers[..., FlowerFeature.URGENCY] = urgency(self._flower_static[..., _T_MAX],
                                                      (self.steps / self.horizons)[:, None])
        b = self._b
        flowers[..., FlowerFeature.IN_REACH] = in_reach(
            self.bee_row[b, self.owner], self.bee_col[b, self.owner], self.flower_row,
            self.flower_col, self.grid) & self.alive[b, self.owner]
        flowers[..., -1] = self.orphan_flags()
        return np.concatenate([self.obs.bee.reshape(B, -1), flowers.reshape(B, -1)], axis=1)

    # ------------------------------------------------------------------ score

    def score(self, index: int = 0) -> Score:
        """What the paper's tables report for scenario `index` so far; kept apart from reward."""
        s, st = self.scenarios[index], {k: v[index] for k, v in self.stats.items()}
        levels = self._priority_level[index]
        n_levels = len(self.cfg.flowers.priorities)
        return Score(
            pollen=float(st["pollen"]),
            pollen_available=float(s.pollen.sum()),
            pollen_lost=float(st["pollen_lost"]),
            flowers=int(st["flowers"]),
            flowers_total=self.M,
            hard_in_window=int(st["hard_in_window"]),
            hard_total=int(s.hard.sum()),
            priorities=tuple(self.cfg.flowers.priorities),
            priority_harvested=tuple(int(x) for x in self.priority_harvested[index]),
            priority_available=tuple(int(x) for x in np.bincount(levels, minlength=n_levels)),
            failures_stochastic=int((self.cause[index] == CAUSE_STOCHASTIC).sum()),
            failures_energy=int((self.cause[index] == CAUSE_ENERGY).sum()),
            failures_lost=int((self.cause[index] == CAUSE_LOST).sum()),
            orphans=int(st["orphans"]),
            orphans_adopted=int(st["orphans_adopted"]),
            orphans_harvested=int(st["orphans_harvested"]),
            claims_rejected=int(st["claims_rejected"]),
            invalid_actions=int(st["invalid"]),
            late_harvests=int(st["late_harvests"]),
            unreachable=int(s.unreachable().sum()),
            reward=float(st["reward"]),
            steps=int(self.steps[index]),
        )


def _as_actions(actions: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Integer actions of the given shape; a value that is not a whole number becomes -1
    (invalid, so it is done as DO_NOTHING) rather than an exception. Bools are refused: a
    mask passed where actions belong is a bug, not a policy's bad choice."""
    if actions is None:
        raise TypeError(f"actions must be an array of shape {shape} of ints, got None")
    act = np.asarray(actions)
    if act.shape != shape:
        raise ValueError(f"actions have shape {act.shape}, expected {shape}")
    if act.dtype.kind in "iu":
        return act.astype(np.int64, copy=False)
    if act.dtype.kind == "b":
        raise TypeError("actions are bools; actions are ints 0..A-1 (an action mask is not "
                        "an action)")
    if act.dtype.kind != "f":
        raise ValueError(f"actions must be numbers, got dtype {act.dtype}")
    vals = act.astype(np.float64)
    whole = np.isfinite(vals) & (vals == np.floor(vals)) & (np.abs(vals) < 2**62)
    return np.where(whole, vals, -1).astype(np.int64)


def _as_claims(claims: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """Claim scores of the given shape, checked on every step, orphans or not."""
    scores = np.asarray(claims)
    if scores.shape != shape:
        raise ValueError(f"claims have shape {scores.shape}, expected {shape} "
                         f"(batch, bees, env.max_orphans)")
    if scores.dtype.kind not in "iuf":
        raise ValueError(f"claims must be real scores, got dtype {scores.dtype}")
    return scores.astype(np.float64, copy=False)
