"""The reference model: the world's step in numpy array form, as it was before the compiled
kernels (bee_sim/core/kernels.py) replaced it, kept only to test them.

tests/test_kernels.py steps it beside `bee_sim.core.World` on random configs and action
streams and asserts every observation, reward and counter is equal, bit for bit. A change
to a rule is made in the core and here, and this file says so by failing until it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bee_sim.config import Config
from bee_sim.core import harvest
from bee_sim.core.actions import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST, n_actions
from bee_sim.core.claims import NO_WINNER, resolve_claims
from bee_sim.core.features import BEE_FEATURES, FLOWER_FEATURES, BeeFeature, FlowerFeature
from bee_sim.core.reach import in_reach
from bee_sim.core.scenario import Scenario
from bee_sim.core.score import Score

_HARVESTED, _T_MAX = FlowerFeature.HARVESTED, FlowerFeature.T_MAX
_URGENCY, _IN_REACH = FlowerFeature.URGENCY, FlowerFeature.IN_REACH

# CAUSE_ENERGY no longer happens (a bee keeps the energy to recharge); older recordings hold it
CAUSE_NONE, CAUSE_STOCHASTIC, CAUSE_ENERGY, CAUSE_LOST = 0, 1, 2, 3
CAUSES = ("none", "stochastic", "energy", "lost")


def urgency(t_max_frac: np.ndarray, now_frac: float) -> np.ndarray:
    """u_j = 1 - max(0, t_max_j - t) / T (sec. 4.5), from the normalised t_max feature."""
    return (1.0 - np.maximum(t_max_frac - np.float32(now_frac), 0.0)).astype(np.float32)


@dataclass(frozen=True, eq=False)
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


@dataclass(frozen=True, eq=False)
class StepResult:
    reward: np.ndarray       # (B, N) float64, eq. 11 (0 for bees that were not active)
    acted: np.ndarray        # (B, N) bool, the bees that were active this step
    failed: np.ndarray       # (B, N) bool, bees that failed during this step
    invalid: np.ndarray      # (B, N) bool, actions done as DO_NOTHING because not allowed
    adopted: np.ndarray      # (B, N) int64, orphans each bee adopted this step
    done: bool               # the horizon is reached (every scenario ends together)


@dataclass(frozen=True, eq=False)
class PendingStep:
    """A step between `begin_step` and `end_step`."""
    reward: np.ndarray
    acted: np.ndarray
    invalid: np.ndarray


class World:
    """B scenarios under one config, stepped in lockstep."""

    def __init__(self, cfg: Config, scenarios: Sequence[Scenario]):
        if not scenarios:
            raise ValueError("World needs at least one scenario")
        first = scenarios[0]
        for s in scenarios:
            if (s.grid, s.n_bees, s.n_flowers, s.horizon) != (first.grid, first.n_bees,
                                                              first.n_flowers, first.horizon):
                raise ValueError("a batch needs scenarios of one shape (grid, bees, flowers, "
                                 "horizon)")
        self.cfg = cfg
        self.scenarios = list(scenarios)
        self.B, self.N, self.M = len(scenarios), first.n_bees, first.n_flowers
        self.grid, self.horizon = first.grid, first.horizon
        self.K, self.O = cfg.env.max_tasks, cfg.env.max_orphans
        self.n_actions = n_actions(self.K)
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
        b = cfg.bee
        g1 = max(self.grid - 1, 1)
        self._bee_scale = np.array([g1, g1, b.capacity, 1, b.energy_max, self.horizon,
                                    cfg.env.steps_left_scale], float)
        self._cost = np.array([b.cost.do_nothing, b.cost.offload, b.cost.recharge,
                               b.cost.harvest], dtype=np.int64)
        # energy a bee may spend on an action other than a recharge: it keeps the energy to
        # recharge, so it never runs out (docs/rules.md, energy)
        self._spend_above = b.energy_min + b.cost.recharge
        # Static flower features, per flower; gathered into slots at reset and on adoption.
        g1 = max(self.grid - 1, 1)
        self._flower_static = np.zeros((self.B, self.M, len(FLOWER_FEATURES)), np.float32)
        self._flower_static[..., FlowerFeature.X] = self.flower_col / g1
        self._flower_static[..., FlowerFeature.Y] = self.flower_row / g1
        self._flower_static[..., FlowerFeature.T_MIN] = self.t_min / self.horizon
        self._flower_static[..., FlowerFeature.T_MAX] = self.t_max / self.horizon
        self._flower_static[..., FlowerFeature.PRIORITY] = self.priority
        self._flower_static[..., FlowerFeature.HARD] = self.hard
        self.reset()

    # ------------------------------------------------------------------ state

    def reset(self) -> Observation:
        B, N, M, K = self.B, self.N, self.M, self.K
        self.t = 0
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
        self.n_tasks = np.zeros((B, N), dtype=np.int64)
        self._init_slots()
        sb, sn, sk, sj = [], [], [], []
        for bi in range(B):
            for j in range(M):
                i = self.owner[bi, j]
                if self.n_tasks[bi, i] >= K:
                    raise ValueError(f"scenario {self.scenarios[bi].seed}: bee {i} holds more "
                                     f"than env.max_tasks={K} flowers; raise env.max_tasks")
                sb.append(bi)
                sn.append(i)
                sk.append(self.n_tasks[bi, i])
                sj.append(j)
                self.n_tasks[bi, i] += 1
        self._put_slots(np.array(sb, np.int64), np.array(sn, np.int64),
                        np.array(sk, np.int64), np.array(sj, np.int64))
        self.stats = {k: np.zeros(B, dtype=np.float64) for k in (
            "pollen", "pollen_lost", "flowers", "hard_in_window", "invalid", "late_harvests",
            "orphans", "orphans_adopted", "orphans_harvested", "claims_rejected",
            "reward")}
        self.priority_harvested = np.zeros((B, len(self.cfg.flowers.priorities)))
        self._pending = False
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
        self.failed_at[which] = self.t
        lost = which[self._b, self.owner] & ~self.harvested
        self.stats["orphans"] += lost.sum(axis=1)
        self._any_orphans = self._any_orphans or bool(lost.any())

    def orphan_flags(self) -> np.ndarray:
        """(B, M) True for orphans: unharvested flowers whose owner has failed."""
        return ~self.harvested & ~self.alive[self._b, self.owner]

    # ------------------------------------------------------------------ step

    def step(self, actions: np.ndarray, claims: np.ndarray | None = None) -> StepResult:
        """Apply one timestep. `actions` (B, N) ints; `claims` (B, N, O) scores or None."""
        return self.end_step(self.begin_step(actions), claims=claims)

    def begin_step(self, actions: np.ndarray) -> PendingStep:
        """Phases 1-3 of a step: actions, energy, rewards.

        A distributed world stops here to have the orphan claims settled elsewhere (by the
        retask node, with `resolve_claims`) and then calls `end_step` with the winners.
        """
        if self.t >= self.horizon:
            raise RuntimeError("the episode is over: call reset()")
        if self._pending:
            raise RuntimeError("begin_step called twice without end_step")
        cfg, rw = self.cfg, self.cfg.reward
        B, N, t, T = self.B, self.N, self.t, self.horizon
        b = self._b
        act = _as_actions(actions, (B, N))
        alive = self.alive
        energy0, load0 = self.energy, self.load

        # 1. legality ---------------------------------------------------------
        in_range = (act >= 0) & (act < self.n_actions)
        is_harvest = in_range & (act >= HARVEST)
        kind = np.where(is_harvest, HARVEST, act)
        slot = np.where(is_harvest, act - HARVEST, 0)
        bn = self._bn
        target = self.task_ids[b, bn, slot]
        target_safe = np.maximum(target, 0)
        # the action mask's rules, on the state as it is now
        mask = self._action_mask()
        allowed = in_range & (np.take_along_axis(
            mask, np.where(in_range, act, 0)[..., None], axis=2)[..., 0] > 0)
        invalid = alive & ~allowed
        # in reach of an unharvested flower that gives nothing now: an attempt out of window
        late = (invalid & is_harvest & self._slot_reach[b, bn, slot]
                & ~self._slot_harvested[b, bn, slot] & ~self._slot_gives[b, bn, slot])
        idle = np.where(mask[..., DO_NOTHING] > 0, DO_NOTHING, GROOM_RECHARGE)
        kind = np.where(invalid, idle, np.where(alive, kind, DO_NOTHING))
        harvesting = kind == HARVEST

        # 2. effects and rewards ----------------------------------------------
        t_min, t_max = self._slot_t_min[b, bn, slot], self._slot_t_max[b, bn, slot]
        in_window = (t_min <= t) & (t <= t_max)
        hard = self._slot_hard[b, bn, slot]
        yield_frac = harvest.share(t, t_min, t_max, hard, cfg.flowers)
        success = harvesting  # the mask allowed only harvests that give pollen
        gained = np.where(success, self._slot_pollen[b, bn, slot] * yield_frac, 0.0)
        stored = np.minimum(gained, cfg.bee.capacity - load0)
        lost = gained - stored

        energy = np.where(alive, energy0 - self._cost[kind], energy0)
        recharge, offload = kind == GROOM_RECHARGE, kind == GROOM_OFFLOAD
        energy = np.where(recharge, cfg.bee.energy_max, energy)
        load = np.where(offload, 0.0, load0 + stored)

        e_max, cap = cfg.bee.energy_max, cfg.bee.capacity
        # the harvest terms pay for the pollen kept: a harvest into a full load earns nothing
        kept = (np.ones_like(gained) if rw.pay_lost_pollen
                else np.divide(stored, gained, out=np.zeros_like(gained), where=gained > 0))
        base = (np.where(success, rw.harvest * yield_frac * kept, 0.0)
                + np.where(kind == DO_NOTHING, rw.do_nothing, 0.0)
                + np.where(offload & (load0 >= rw.useful_offload_above * cap), rw.groom, 0.0)
                + np.where(recharge & (energy0 < rw.useful_recharge_below * e_max), rw.groom, 0.0)
                + np.where(alive & self._harvestable_now & ~success, rw.missed_harvest, 0.0)
                + np.where(lost > 0, rw.missed_offload, 0.0)
                + np.where(alive & (energy0 < rw.low_energy_below * e_max) & ~recharge,
                           rw.missed_recharge, 0.0))
        deadline = np.where(success & hard & in_window, rw.hard_deadline * kept, 0.0)
        reward = (T - t) / T * (base + deadline)
        reward = np.where(alive, reward, 0.0)

        if success.any():
            reward += self._cooperation(success, target_safe) * kept
            eb, en = np.nonzero(success)
            ef = target_safe[eb, en]
            self.harvested[eb, ef] = True
            self.harvested_at[eb, ef] = t
            self._slot_harvested[eb, en, slot[eb, en]] = True
            st = self.stats
            np.add.at(st["flowers"], eb, 1)
            np.add.at(st["hard_in_window"], eb, (hard & in_window)[eb, en])
            np.add.at(st["orphans_harvested"], eb, self.adopted[eb, ef])
            np.add.at(self.priority_harvested, (eb, self._priority_level[eb, ef]), 1)
        self.stats["pollen"] += stored.sum(axis=1)
        self.stats["pollen_lost"] += lost.sum(axis=1)
        self.stats["invalid"] += invalid.sum(axis=1)
        self.stats["late_harvests"] += late.sum(axis=1)
        self.stats["reward"] += reward.sum(axis=1)
        self.energy, self.load = energy, load

        # 3. energy failures: none; the mask keeps every bee the energy to recharge
        acted = alive.copy()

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
        B, N, T, t = self.B, self.N, self.horizon, self.t
        acted = pending.acted
        # 4. orphan claims ----------------------------------------------------
        adopted = np.zeros((B, N), dtype=np.int64)
        if claims is not None and self.obs.orphan_mask.any():
            claims = np.asarray(claims, dtype=np.float64)
            if claims.shape != (B, N, self.O):
                raise ValueError(f"claims have shape {claims.shape}, expected {(B, N, self.O)}")
            winners = resolve_claims(claims, *self.claim_context(),
                                     self.cfg.retask.adopt_threshold)
        if winners is not None:
            adopted = self._adopt(np.asarray(winners, dtype=np.int64))
        self._pending = False

        # 5. move, advance time; 6. scheduled failures ------------------------
        self.bee_col = np.where(self.alive, (self.bee_col + 1) % self.grid, self.bee_col)
        self.t = t + 1
        if self.t < T:
            self._fail(self.alive & (self.fail_step == self.t), CAUSE_STOCHASTIC)
        failed = acted & ~self.alive

        # 7. observe ----------------------------------------------------------
        self.obs = self._observe()
        return StepResult(reward=pending.reward, acted=acted, failed=failed,
                          invalid=pending.invalid, adopted=adopted, done=self.t >= T)

    def _cooperation(self, success: np.ndarray, target: np.ndarray) -> np.ndarray:
        """phi(b_i, f_j) * rho_j of eqs. 8-9 for each successful harvest; not time-decayed."""
        co = self.cfg.reward.cooperation
        eb, en = np.nonzero(success)
        ef = target[eb, en]
        frow, rho, brow = self.flower_row[eb, ef], self.priority[eb, ef], self.bee_row[eb, en]
        # other active bees whose trajectory band covers f_j could take it
        others = (self.alive[eb] & (np.abs(self.bee_row[eb] - frow[:, None]) <= 1)
                  & (np.arange(self.N)[None, :] != en[:, None])).any(axis=1)
        # alternatives A_bi: unharvested flowers within +-1 row of the bee's trajectory
        alt = ~self.harvested[eb] & (np.abs(self.flower_row[eb] - brow[:, None]) <= 1)
        alt[np.arange(len(ef)), ef] = False
        has_alt = alt.any(axis=1)
        min_rho = np.where(alt, self.priority[eb], np.inf).min(axis=1)
        all_same = np.where(alt, self.priority[eb] == rho[:, None], True).all(axis=1)
        phi = np.where(others, np.where(rho <= min_rho, co.low, 0.0),
                       np.where(~has_alt, co.none, np.where(all_same, co.same, co.alt)))
        out = np.zeros(success.shape)
        out[eb, en] = phi * rho
        return out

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

    # ------------------------------------------------------------------ observation

    def _observe(self) -> Observation:
        B, N, T, t = self.B, self.N, self.horizon, self.t
        b, bn = self._b, self._bn

        # own task set
        reach = self._slot_reach_at[b, bn, self.bee_col]                       # (B, N, K)
        self._slot_reach = reach
        harvested = self._slot_harvested
        tasks = self._slot_static.copy()
        tasks[..., _HARVESTED] = harvested
        tasks[..., _URGENCY] = np.where(self._slot_filled,
                                        urgency(self._slot_static[..., _T_MAX], t / T), 0.0)
        tasks[..., _IN_REACH] = reach
        open_ = reach & ~harvested
        # "can pay" and "gives pollen": an action is allowed only if it changes the world as
        # its name says and the bee has the energy for it (docs/rules.md, energy)
        self._slot_gives = (self._slot_pollen * harvest.share(
            t, self._slot_t_min, self._slot_t_max, self._slot_hard, self.cfg.flowers)) > 0
        action_mask = self._action_mask()
        dead = ~self.alive
        if dead.any():
            action_mask[dead] = 0
            action_mask[dead, DO_NOTHING] = 1
        # a harvest the bee should not pass up (the missed-harvest penalty of the next step)
        self._harvestable_now = (open_ & harvest.not_to_pass_up(
            t, self._slot_t_min, self._slot_t_max, self._slot_hard, self.cfg.flowers)).any(axis=2)

        # shared orphan list: the first O orphans by flower id, built only where there are any
        orphan_ids, orphans, orphan_mask = self._orphan_list()

        bee = np.empty((B, N, len(BEE_FEATURES)))
        bee[..., BeeFeature.X] = self.bee_col
        bee[..., BeeFeature.Y] = self.bee_row
        bee[..., BeeFeature.LOAD] = self.load
        bee[..., BeeFeature.TERMINATED] = dead
        bee[..., BeeFeature.ENERGY] = self.energy
        bee[..., BeeFeature.TIME] = t
        bee[..., BeeFeature.STEPS_LEFT] = min(T - t, self._bee_scale[BeeFeature.STEPS_LEFT])
        bee = (bee / self._bee_scale).astype(np.float32)  # divide in float64: exact rounding
        return Observation(bee=bee, tasks=tasks, task_mask=self._slot_filled.view(np.int8).copy(),
                           orphans=orphans, orphan_mask=orphan_mask, action_mask=action_mask,
                           task_ids=self.task_ids.copy(), orphan_ids=orphan_ids)

    def _action_mask(self) -> np.ndarray:
        """(B, N, A) int8: the actions the rules allow an active bee in the state as it is now
        (the observation's mask, and the check of `begin_step`). "Can pay": an action other
        than a recharge must leave the energy for a recharge; "gives": a harvest must give
        pollen and an offload needs a load (docs/rules.md, energy)."""
        pays = (self.energy - self._spend_above)[..., None] >= self._cost      # (B, N, 4)
        mask = np.empty((self.B, self.N, self.n_actions), np.int8)
        mask[..., DO_NOTHING] = pays[..., DO_NOTHING]
        mask[..., GROOM_OFFLOAD] = pays[..., GROOM_OFFLOAD] & (self.load > 0)
        mask[..., GROOM_RECHARGE] = 1
        mask[..., HARVEST:] = (self._slot_reach & ~self._slot_harvested & self._slot_gives
                               & pays[..., HARVEST:])
        return mask

    def _orphan_list(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The shared orphan list: the first O orphans by flower id, per scenario, as each bee
        sees it (in-reach is per bee). Built only in the scenarios that have orphans."""
        B, N, O, T, t = self.B, self.N, self.O, self.horizon, self.t
        orphan_ids = np.full((B, O), -1, dtype=np.int64)
        orphans = np.zeros((B, N, O, len(FLOWER_FEATURES)), np.float32)
        orphan_mask = np.zeros((B, N, O), dtype=np.int8)
        if not self._any_orphans:
            return orphan_ids, orphans, orphan_mask
        flags = self.orphan_flags()
        envs = np.flatnonzero(flags.any(axis=1))
        sub = flags[envs]
        rank = np.cumsum(sub, axis=1) - 1
        lb, lj = np.nonzero(sub & (rank < O))
        ids = np.full((envs.size, O), -1, dtype=np.int64)
        ids[lb, rank[lb, lj]] = lj
        filled = ids >= 0
        safe = np.maximum(ids, 0)
        eb = envs[:, None]
        feats = self._flower_static[eb, safe]                                # (E, O, 9)
        feats[..., _URGENCY] = urgency(feats[..., _T_MAX], t / T)
        feats[~filled] = 0.0
        sub_obs = np.repeat(feats[:, None], N, axis=1)                       # (E, N, O, 9)
        sub_obs[..., _IN_REACH] = in_reach(
            self.bee_row[envs][..., None], self.bee_col[envs][..., None],
            self.flower_row[eb, safe][:, None], self.flower_col[eb, safe][:, None],
            self.grid) & filled[:, None]
        orphans[envs] = sub_obs
        orphan_ids[envs] = ids
        orphan_mask[envs] = filled[:, None]
        return orphan_ids, orphans, orphan_mask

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
            steps=self.t,
        )


def _as_actions(actions: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Integer actions of the given shape; a value that is not a whole number becomes -1
    (invalid, so it is done as DO_NOTHING) rather than an exception."""
    act = np.asarray(actions)
    if act.shape != shape:
        raise ValueError(f"actions have shape {act.shape}, expected {shape}")
    if act.dtype.kind in "iu":
        return act.astype(np.int64)
    if act.dtype.kind not in "bf":
        raise ValueError(f"actions must be numbers, got dtype {act.dtype}")
    vals = act.astype(np.float64)
    whole = np.isfinite(vals) & (vals == np.floor(vals)) & (np.abs(vals) < 2**62)
    return np.where(whole, vals, -1).astype(np.int64)
