"""The loops of one world step, compiled: what `World` does per bee and per task slot.

At B = 1 a step of array operations costs its ~150 numpy calls' overhead (~190 us), not its
arithmetic; at B = 1,024 it costs the temporaries those calls allocate. These loops visit
each bee and slot once, compiled by numba (a dependency of the package; without it, or with
`NUMBA_DISABLE_JIT=1`, the same code runs as plain Python, slowly).

Every float is computed in the order, and at the precision, of the array form it replaced,
so trajectories are bit-for-bit those of earlier releases (tests/test_rules.py holds the
reference model). The window and reach rules come from `harvest.py` and `reach.py`, in the
scalar forms kept there beside the array forms.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from .actions import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST
from .features import BeeFeature, FlowerFeature
from .harvest import not_to_pass_up_at, share_at
from .reach import in_reach_at

_KERNELS: list[str] = []   # the module's functions to compile


def _compiled(fn: Any) -> Any:
    """Mark `fn` to be compiled by `compile_kernels`; until then it is plain Python."""
    _KERNELS.append(fn.__name__)
    return fn


@functools.cache
def compile_kernels() -> None:
    """Replace the kernels by numba's compiled versions, once per process.

    Called by `World()`, not on import: a process that never steps a world (a bee's agent
    node) does not pay numba's import (about 0.3 s and 70 MB). The compiled code is cached
    beside this file, so only the first process after a change compiles (a few seconds)."""
    try:
        from numba import njit
    except ImportError:  # pragma: no cover - numba is a dependency; the loops still run
        return
    names = globals()
    for name in _KERNELS:
        names[name] = njit(cache=True, nogil=True, error_model="numpy")(names[name])


_share = share_at
_not_to_pass_up = not_to_pass_up_at
_in_reach = in_reach_at
_KERNELS += ["_share", "_not_to_pass_up", "_in_reach"]

_X, _Y, _HARVESTED = int(FlowerFeature.X), int(FlowerFeature.Y), int(FlowerFeature.HARVESTED)
_T_MAX, _URGENCY, _IN_REACH = (int(FlowerFeature.T_MAX), int(FlowerFeature.URGENCY),
                               int(FlowerFeature.IN_REACH))
_B_X, _B_Y, _B_LOAD, _B_TERM, _B_ENERGY, _B_TIME, _B_LEFT = (int(f) for f in BeeFeature)
_DN, _OFF, _REC, _HV = DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST

# a scenario's counters, rows of the (len(STATS), B) array `World._stats`
STATS = ("flowers", "hard_in_window", "invalid", "late_harvests", "orphans_harvested",
         "pollen", "pollen_lost", "reward", "orphans", "orphans_adopted", "claims_rejected")
(_FLOWERS, _HARD_IN_WINDOW, _INVALID, _LATE, _ORPHANS_HARVESTED, _POLLEN, _POLLEN_LOST,
 _REWARD, _ORPHANS) = range(9)


@_compiled
def _sum_block(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise sum of a block of at most 128 values: eight partial sums."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = a[lo:lo + 8].copy()
    i = 8
    while i < n - n % 8:
        for j in range(8):
            r[j] += a[lo + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@_compiled
def _sum(a: np.ndarray) -> float:
    """a.sum() as numpy sums a row, bit for bit, so a score's floats do not depend on
    whether a loop or numpy added them up. numpy halves a row longer than 128 (at a
    multiple of 8) and adds the halves' sums; this walks that tree with a stack (a
    recursive function does not survive numba's cache)."""
    n = a.shape[0]
    if n <= 128:
        return _sum_block(a, 0, n)
    los, ns = np.empty(64, np.int64), np.empty(64, np.int64)
    phase, vals = np.zeros(64, np.int64), np.empty(64)
    top, nv = 0, 0
    los[0], ns[0] = 0, n
    while top >= 0:
        lo, m = los[top], ns[top]
        if m <= 128:
            vals[nv] = _sum_block(a, lo, m)
            nv += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if phase[top] == 0:      # the first half
            phase[top] = 1
            top += 1
            los[top], ns[top], phase[top] = lo, half, 0
        elif phase[top] == 1:    # the second half
            phase[top] = 2
            top += 1
            los[top], ns[top], phase[top] = lo + half, m - half, 0
        else:                    # both done: add them
            vals[nv - 2] += vals[nv - 1]
            nv -= 1
            phase[top] = 0
            top -= 1
    return vals[0]


@_compiled
def _allowed(kind: int, spare: int, load: float, reach: bool, done: bool, gives: bool,
             cost: np.ndarray) -> bool:
    """What the rules allow an active bee (docs/rules.md, energy): a recharge always; any
    other action only if it leaves the energy for a recharge (`spare` is the energy above
    that reserve; `cost` is indexed by action kind), an offload only with a load, and a
    harvest only of an unharvested flower in reach that gives pollen now."""
    if kind == _REC:
        return True
    if spare < cost[kind]:
        return False
    if kind == _OFF:
        return load > 0
    if kind == _HV:
        return reach and not done and gives
    return True


@_compiled
def _urgency(t_max_frac: np.float32, now_frac: np.float32) -> np.float32:
    """u_j = 1 - max(0, t_max_j - t) / T, in float32 as `views.urgency`."""
    gap = np.float32(t_max_frac - now_frac)
    if gap < np.float32(0.0):
        gap = np.float32(0.0)
    return np.float32(np.float32(1.0) - gap)


@_compiled
def observe(t: np.ndarray, horizon: np.ndarray, bee_col: np.ndarray, bee_row: np.ndarray,
            energy: np.ndarray, load: np.ndarray, alive: np.ndarray, bee_scale: np.ndarray,
            slot_filled: np.ndarray, slot_static: np.ndarray, slot_t_min: np.ndarray,
            slot_t_max: np.ndarray, slot_hard: np.ndarray, slot_harvested: np.ndarray,
            slot_pollen: np.ndarray, slot_reach_at: np.ndarray, cost: np.ndarray,
            spend_above: int, early_yield: float, late_yield: float, capacity: float,
            mask_pays: bool, bee: np.ndarray, tasks: np.ndarray, action_mask: np.ndarray,
            slot_reach: np.ndarray, slot_gives: np.ndarray, harvestable_now: np.ndarray) -> None:
    """Each bee's own view (bee features, task slots, action mask), written into the outputs.

    `action_mask` is what the rules allow an active bee, and DO_NOTHING alone for a failed
    one; with `mask_pays` it also leaves out harvests into a full load (they would keep
    nothing). `slot_reach`, `slot_gives` and `harvestable_now` are kept for the next step."""
    B, N, K = slot_filled.shape
    F = slot_static.shape[3]
    for b in range(B):
        tb = t[b]
        time_frac = tb / horizon[b]
        now_frac = np.float32(time_frac)
        left = min(horizon[b] - tb, bee_scale[_B_LEFT]) / bee_scale[_B_LEFT]
        for i in range(N):
            col = bee_col[b, i]
            spare = energy[b, i] - spend_above
            active = alive[b, i]
            may_harvest = active and not (mask_pays and load[b, i] >= capacity)
            now = False
            for k in range(K):
                if not slot_filled[b, i, k]:  # an empty slot: zeros, never in reach
                    for f in range(F):
                        tasks[b, i, k, f] = 0.0
                    slot_reach[b, i, k] = False
                    slot_gives[b, i, k] = False
                    action_mask[b, i, _HV + k] = 0
                    continue
                reach = slot_reach_at[b, i, col, k]
                done = slot_harvested[b, i, k]
                for f in range(F):
                    tasks[b, i, k, f] = slot_static[b, i, k, f]
                tasks[b, i, k, _HARVESTED] = np.float32(1.0) if done else np.float32(0.0)
                tasks[b, i, k, _URGENCY] = _urgency(slot_static[b, i, k, _T_MAX], now_frac)
                tasks[b, i, k, _IN_REACH] = np.float32(1.0) if reach else np.float32(0.0)
                lo, hi, hard = slot_t_min[b, i, k], slot_t_max[b, i, k], slot_hard[b, i, k]
                gives = slot_pollen[b, i, k] * _share(tb, lo, hi, hard, early_yield,
                                                      late_yield) > 0
                slot_reach[b, i, k] = reach
                slot_gives[b, i, k] = gives
                action_mask[b, i, _HV + k] = may_harvest and _allowed(_HV, spare, 0.0, reach,
                                                                      done, gives, cost)
                # a harvest the bee should not pass up (the missed-harvest penalty's test)
                if active and reach and not done and _not_to_pass_up(tb, lo, hi, hard,
                                                                     late_yield):
                    now = True
            for kind in (_DN, _OFF, _REC):
                action_mask[b, i, kind] = (_allowed(kind, spare, load[b, i], False, False, False,
                                                    cost) if active else kind == _DN)
            harvestable_now[b, i] = now
            # divided in float64, then rounded: as the array form's exact rounding
            bee[b, i, _B_X] = np.float32(col / bee_scale[0])
            bee[b, i, _B_Y] = np.float32(bee_row[b, i] / bee_scale[1])
            bee[b, i, _B_LOAD] = np.float32(load[b, i] / bee_scale[2])
            bee[b, i, _B_TERM] = np.float32(0.0) if active else np.float32(1.0)
            bee[b, i, _B_ENERGY] = np.float32(energy[b, i] / bee_scale[4])
            bee[b, i, _B_TIME] = np.float32(time_frac)
            bee[b, i, _B_LEFT] = np.float32(left)


@_compiled
def orphan_list(t: np.ndarray, horizon: np.ndarray, harvested: np.ndarray, owner: np.ndarray,
                alive: np.ndarray, flower_static: np.ndarray, flower_row: np.ndarray,
                flower_col: np.ndarray, bee_row: np.ndarray, bee_col: np.ndarray, grid: int,
                orphan_ids: np.ndarray, orphans: np.ndarray, orphan_mask: np.ndarray) -> None:
    """The shared orphan list: the first O orphans by flower id (unharvested flowers whose
    owner has failed), as each bee sees it (in-reach is per bee). Outputs start zeroed and
    `orphan_ids` at -1."""
    B, M = harvested.shape
    N, O, F = orphans.shape[1], orphans.shape[2], orphans.shape[3]
    for b in range(B):
        now_frac = np.float32(t[b] / horizon[b])
        n = 0
        for j in range(M):
            if n == O:
                break
            if harvested[b, j] or alive[b, owner[b, j]]:
                continue
            orphan_ids[b, n] = j
            u = _urgency(flower_static[b, j, _T_MAX], now_frac)
            for i in range(N):
                for f in range(F):
                    orphans[b, i, n, f] = flower_static[b, j, f]
                orphans[b, i, n, _URGENCY] = u
                orphans[b, i, n, _IN_REACH] = (
                    np.float32(1.0) if _in_reach(bee_row[b, i], bee_col[b, i], flower_row[b, j],
                                                 flower_col[b, j], grid) else np.float32(0.0))
                orphan_mask[b, i, n] = 1
            n += 1


@_compiled
def act(actions: np.ndarray, t: np.ndarray, horizon: np.ndarray, alive: np.ndarray,
        energy: np.ndarray, load: np.ndarray, n_actions: int, task_ids: np.ndarray,
        slot_t_min: np.ndarray, slot_t_max: np.ndarray, slot_hard: np.ndarray,
        slot_harvested: np.ndarray, slot_pollen: np.ndarray, slot_reach: np.ndarray,
        slot_gives: np.ndarray, harvestable_now: np.ndarray, cost: np.ndarray,
        spend_above: int, energy_max: int, capacity: float, early_yield: float, late_yield: float,
        rw: np.ndarray, pay_lost_pollen: bool, cooperation: np.ndarray,
        bee_row: np.ndarray, flower_row: np.ndarray, priority: np.ndarray,
        harvested: np.ndarray, harvested_at: np.ndarray, adopted: np.ndarray,
        priority_level: np.ndarray, priority_harvested: np.ndarray, stats: np.ndarray,
        reward: np.ndarray, invalid: np.ndarray) -> None:
    """Phases 1-3 of a step (module docstring of world.py): legality, effects, rewards.

    `energy` and `load` are updated in place. `rw` holds the reward terms in the order
    harvest, groom, do_nothing, missed_harvest, missed_offload, missed_recharge,
    hard_deadline, useful_offload_above, useful_recharge_below, low_energy_below;
    `cooperation` low, alt, same, none; `stats` is `World._stats`."""
    B, N = actions.shape
    A = n_actions
    r_harvest, r_groom, r_idle, r_missed_h, r_missed_o, r_missed_r, r_deadline = rw[:7]
    useful_off, useful_rec, low_energy = rw[7], rw[8], rw[9]
    e_max = energy_max
    success = np.zeros(N, dtype=np.bool_)
    target = np.zeros(N, dtype=np.int64)
    slots = np.zeros(N, dtype=np.int64)
    kept_of = np.zeros(N)
    stored_of, lost_of = np.zeros(N), np.zeros(N)
    for b in range(B):
        tb, T = t[b], horizon[b]
        decay = (T - tb) / T
        over = tb >= T  # an episode that has ended waits for the others of its batch
        for i in range(N):
            success[i] = False
            reward[b, i] = 0.0
            invalid[b, i] = False
            stored_of[i] = 0.0
            lost_of[i] = 0.0
            if over or not alive[b, i]:
                continue
            a = actions[b, i]
            in_range = 0 <= a < A
            is_harvest = in_range and a >= _HV
            slot = a - _HV if is_harvest else 0
            kind = _HV if is_harvest else a
            energy0, load0 = energy[b, i], load[b, i]
            spare = energy0 - spend_above
            reach, done = slot_reach[b, i, slot], slot_harvested[b, i, slot]
            gives = slot_gives[b, i, slot]
            # the rules on the state as it is (the observation's mask, unless it was changed)
            if not (in_range and _allowed(kind, spare, load0, reach, done, gives, cost)):
                invalid[b, i] = True
                stats[_INVALID, b] += 1
                if is_harvest and reach and not done and not gives:
                    stats[_LATE, b] += 1  # in reach, unharvested, gives nothing: out of window
                kind = _DN if _allowed(_DN, spare, load0, False, False, False, cost) else _REC
            tmin, tmax = slot_t_min[b, i, slot], slot_t_max[b, i, slot]
            hard = slot_hard[b, i, slot]
            in_window = tmin <= tb <= tmax
            harvesting = kind == _HV
            yield_frac = _share(tb, tmin, tmax, hard, early_yield, late_yield)
            gained = slot_pollen[b, i, slot] * yield_frac if harvesting else 0.0
            stored = min(gained, capacity - load0)
            lost = gained - stored
            recharge, offload = kind == _REC, kind == _OFF
            energy[b, i] = e_max if recharge else energy0 - cost[kind]
            load[b, i] = 0.0 if offload else load0 + stored
            stored_of[i], lost_of[i] = stored, lost
            # the harvest terms pay for the pollen kept: a harvest into a full load earns 0
            if pay_lost_pollen:
                kept = 1.0
            else:
                kept = stored / gained if gained > 0 else 0.0
            base = r_harvest * yield_frac * kept if harvesting else 0.0
            base += r_idle if kind == _DN else 0.0
            base += r_groom if offload and load0 >= useful_off * capacity else 0.0
            base += r_groom if recharge and energy0 < useful_rec * e_max else 0.0
            base += r_missed_h if harvestable_now[b, i] and not harvesting else 0.0
            base += r_missed_o if lost > 0 else 0.0
            base += r_missed_r if energy0 < low_energy * e_max and not recharge else 0.0
            deadline = r_deadline * kept if harvesting and hard and in_window else 0.0
            reward[b, i] = decay * (base + deadline)
            if harvesting:
                success[i] = True
                target[i] = task_ids[b, i, slot]
                slots[i] = slot
                kept_of[i] = kept
                stats[_FLOWERS, b] += 1
                stats[_HARD_IN_WINDOW, b] += 1 if hard and in_window else 0
        # cooperation (eqs. 8-9) sees the flowers as they were before this step's harvests
        for i in range(N):
            if success[i]:
                reward[b, i] += _cooperation(b, i, target[i], alive, bee_row, flower_row,
                                             priority, harvested, cooperation) * kept_of[i]
        for i in range(N):
            if success[i]:
                f = target[i]
                harvested[b, f] = True
                harvested_at[b, f] = tb
                slot_harvested[b, i, slots[i]] = True
                stats[_ORPHANS_HARVESTED, b] += 1 if adopted[b, f] else 0
                priority_harvested[b, priority_level[b, f]] += 1
        stats[_POLLEN, b] += _sum(stored_of)
        stats[_POLLEN_LOST, b] += _sum(lost_of)
        stats[_REWARD, b] += _sum(reward[b])


NEW_ORPHANS, ENDED = 1, 2  # the flags `advance` returns


@_compiled
def advance(alive: np.ndarray, bee_col: np.ndarray, grid: int, steps: np.ndarray,
            horizon: np.ndarray, fail_step: np.ndarray, owner: np.ndarray,
            harvested: np.ndarray, cause: np.ndarray, failed_at: np.ndarray, stochastic: int,
            stats: np.ndarray, failed: np.ndarray, ended: np.ndarray) -> int:
    """Phases 5-6: active bees move one column (wrapping), t <- t + 1, and the bees whose
    failure step is the new t fail (their unharvested tasks become orphans); a scenario
    that had reached its horizon stays as it is. Returns
    NEW_ORPHANS | ENDED: whether a new orphan appeared, whether a scenario has ended."""
    B, N = alive.shape
    M = owner.shape[1]
    news = 0
    for b in range(B):
        for i in range(N):
            failed[b, i] = False
        if steps[b] >= horizon[b]:  # ended before this step: it waits
            ended[b] = True
            news |= ENDED
            continue
        steps[b] += 1
        t = steps[b]
        ended[b] = t >= horizon[b]
        if ended[b]:
            news |= ENDED
        for i in range(N):
            if not alive[b, i]:
                continue
            bee_col[b, i] = (bee_col[b, i] + 1) % grid
            if t < horizon[b] and fail_step[b, i] == t:
                alive[b, i] = False
                failed[b, i] = True
                cause[b, i] = stochastic
                failed_at[b, i] = t
                for j in range(M):
                    if owner[b, j] == i and not harvested[b, j]:
                        stats[_ORPHANS, b] += 1
                        news |= NEW_ORPHANS
    return news


@_compiled
def _cooperation(b: int, i: int, f: int, alive: np.ndarray, bee_row: np.ndarray,
                 flower_row: np.ndarray, priority: np.ndarray, harvested: np.ndarray,
                 co: np.ndarray) -> float:
    """phi(b_i, f_j) * rho_j of eqs. 8-9 for bee i's harvest of flower f; not time-decayed."""
    N, M = bee_row.shape[1], flower_row.shape[1]
    frow, rho, brow = flower_row[b, f], priority[b, f], bee_row[b, i]
    # other active bees whose trajectory band covers f_j could take it
    others = False
    for k in range(N):
        if k != i and alive[b, k] and abs(bee_row[b, k] - frow) <= 1:
            others = True
    # alternatives A_bi: unharvested flowers within +-1 row of the bee's trajectory
    has_alt, all_same, min_rho = False, True, np.inf
    for m in range(M):
        if m != f and not harvested[b, m] and abs(flower_row[b, m] - brow) <= 1:
            has_alt = True
            min_rho = min(min_rho, priority[b, m])
            all_same = all_same and priority[b, m] == rho
    if others:
        phi = co[0] if rho <= min_rho else 0.0
    elif not has_alt:
        phi = co[3]
    else:
        phi = co[2] if all_same else co[1]
    return phi * rho


@_compiled
def step(actions: np.ndarray, t: np.ndarray, horizon: np.ndarray, alive: np.ndarray,
         energy: np.ndarray, load: np.ndarray, n_actions: int, task_ids: np.ndarray,
         slot_t_min: np.ndarray, slot_t_max: np.ndarray, slot_hard: np.ndarray,
         slot_harvested: np.ndarray, slot_pollen: np.ndarray, slot_reach: np.ndarray,
         slot_gives: np.ndarray, harvestable_now: np.ndarray, cost: np.ndarray,
         spend_above: int, energy_max: int, capacity: float, early_yield: float,
         late_yield: float, rw: np.ndarray, pay_lost_pollen: bool, cooperation: np.ndarray,
         bee_row: np.ndarray, flower_row: np.ndarray, priority: np.ndarray,
         harvested: np.ndarray, harvested_at: np.ndarray, adopted: np.ndarray,
         priority_level: np.ndarray, priority_harvested: np.ndarray, stats: np.ndarray,
         reward: np.ndarray, invalid: np.ndarray,
         bee_col: np.ndarray, grid: int, fail_step: np.ndarray, owner: np.ndarray,
         cause: np.ndarray, failed_at: np.ndarray, stochastic: int, failed: np.ndarray,
         ended: np.ndarray,
         bee_scale: np.ndarray, slot_filled: np.ndarray, slot_static: np.ndarray,
         slot_reach_at: np.ndarray, mask_pays: bool, bee: np.ndarray, tasks: np.ndarray,
         action_mask: np.ndarray,
         any_orphans: bool, flower_static: np.ndarray, flower_col: np.ndarray,
         orphan_ids: np.ndarray, orphans: np.ndarray, orphan_mask: np.ndarray) -> int:
    """A whole step with no orphan claim to settle: `act`, `advance`, `observe` and, where
    there are orphans after it, `orphan_list`, in one call (at B = 1 the calls' overhead
    is most of a step's time). Returns `advance`'s flags."""
    act(actions, t, horizon, alive, energy, load, n_actions, task_ids, slot_t_min, slot_t_max,
        slot_hard, slot_harvested, slot_pollen, slot_reach, slot_gives, harvestable_now, cost,
        spend_above, energy_max, capacity, early_yield, late_yield, rw, pay_lost_pollen,
        cooperation, bee_row, flower_row, priority, harvested, harvested_at, adopted,
        priority_level, priority_harvested, stats, reward, invalid)
    news = advance(alive, bee_col, grid, t, horizon, fail_step, owner, harvested, cause,
                   failed_at, stochastic, stats, failed, ended)
    observe(t, horizon, bee_col, bee_row, energy, load, alive, bee_scale, slot_filled,
            slot_static, slot_t_min, slot_t_max, slot_hard, slot_harvested, slot_pollen,
            slot_reach_at, cost, spend_above, early_yield, late_yield, capacity, mask_pays, bee,
            tasks, action_mask, slot_reach, slot_gives, harvestable_now)
    if any_orphans or news & NEW_ORPHANS:
        orphan_list(t, horizon, harvested, owner, alive, flower_static, flower_row,
                    flower_col, bee_row, bee_col, grid, orphan_ids, orphans, orphan_mask)
    return news
