"""The MILP of section 4.9 on the world's own rules, as a PuLP problem (docs/milp.md).

Variables, for the harvest options of `candidates`:

- x[e] in {0, 1}: bee b(e) harvests flower f(e) at step t(e);
- where the load can bind (a run of harvest steps that could exceed C_max): s[i, t] >= 0, the
  pollen actually stored, and L[i, t] >= 0, the load before step t;
- where energy can bind (see `energy_free`): o[i, t], r[i, t] in {0, 1} (offload, recharge)
  and D[i, t] >= 0, the energy spent since the last recharge.

Constraints: one harvest per flower; one action per bee per step; capacity (pollen beyond
C_max is lost, an offload empties the load); energy, the world's rule (docs/rules.md): an
action other than a recharge must leave the energy for a recharge, E - c >= E_min + c_recharge,
and a recharge restores E_max, so no bee runs out; at most `env.max_tasks` task-set slots per bee
(oracle adoptions). Where energy cannot bind, offloading at every step without a harvest is
optimal and costs nothing, so the load resets there and no offload variable is needed.

PuLP is imported by `build`, not with the package: it is an optional dependency (`bee-sim
episode` and the world library run without it) and takes a tenth of a second to import.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..config import Config
from .candidates import Candidates

if TYPE_CHECKING:
    import pulp


@dataclass
class BeeModel:
    """The per-bee state variables, kept so a solution can be read back into a plan."""
    energy: bool                                   # energy tracked (o, r, D variables)
    offload: dict[int, pulp.LpVariable] = field(default_factory=dict)
    recharge: dict[int, pulp.LpVariable] = field(default_factory=dict)


@dataclass
class Model:
    problem: pulp.LpProblem
    x: list[pulp.LpVariable]            # one per candidate row
    cand: Candidates
    bees: list[BeeModel]
    pollen: pulp.LpAffineExpression     # the pollen part of the objective
    n_binaries: int
    n_constraints: int


def energy_budget(cfg: Config) -> int:
    """Energy a bee may spend between two recharges: down to E_min + c_recharge, the energy it
    keeps to recharge (docs/rules.md)."""
    b = cfg.bee
    return b.energy_max - b.energy_min - b.cost.recharge


def energy_free(cfg: Config, cand: Candidates) -> np.ndarray:
    """(N,) True where energy never binds bee i, whatever it does.

    The world allows only a harvest that gives pollen (each flower once) and an offload with
    a load (so at most one after each harvest), so bee i spends at most A_i*c_idle +
    H_i*(c_harvest - c_idle) + H_i*(c_offload - c_idle) over its A_i active steps, H_i being
    the flowers it has options on. If that stays within `energy_budget`, every action stays
    allowed and the energy constraints are redundant: they are left out.
    """
    c = cfg.bee.cost
    budget = energy_budget(cfg)
    distinct = np.zeros(cand.n_bees, dtype=np.int64)
    if len(cand):
        pairs = np.unique(cand.bee * cand.n_flowers + cand.flower)
        distinct = np.bincount(pairs // cand.n_flowers, minlength=cand.n_bees)
    worst = (cand.active * c.do_nothing + distinct * max(c.harvest - c.do_nothing, 0)
             + distinct * max(c.offload - c.do_nothing, 0))
    return worst <= budget


def build(cfg: Config, cand: Candidates, own_tasks: np.ndarray,
          priority: np.ndarray | None = None, priority_weight: float = 0.0,
          high_priority: float | None = None) -> Model:
    """The problem for `cand`. `own_tasks` (N,) is each bee's initial task-set size (for the
    slot limit on adoptions). With `priority_weight` > 0 the objective adds
    lambda * rho_j for each harvested flower of the highest priority level (F_h of eq. 2)."""
    import pulp  # optional and slow to import: loaded by the first MILP built
    prob = pulp.LpProblem(f"bee_{cand.variant}", pulp.LpMaximize)
    E = len(cand)
    var = prob.add_variable
    x = [var(f"x{e}", cat=pulp.LpBinary) for e in range(E)]
    C = float(cfg.bee.capacity)
    cost = cfg.bee.cost
    budget = energy_budget(cfg)
    free = energy_free(cfg, cand)
    n_cons = 0

    def add(constraint: pulp.LpConstraint) -> None:
        nonlocal n_cons
        prob.addConstraint(constraint)
        n_cons += 1

    # one harvest per flower
    order = np.argsort(cand.flower, kind="stable")
    for rows in np.split(order, np.flatnonzero(np.diff(cand.flower[order])) + 1):
        if len(rows) > 1:
            add(pulp.lpSum(x[e] for e in rows) <= 1)

    # group the options by (bee, step)
    key = cand.bee * cand.horizon + cand.step
    order = np.lexsort((cand.flower, key))
    at: dict[tuple[int, int], np.ndarray] = {}
    option_steps: list[list[int]] = [[] for _ in range(cand.n_bees)]  # each bee's, in order
    if E:
        for rows in np.split(order, np.flatnonzero(np.diff(key[order])) + 1):
            i, t = int(cand.bee[rows[0]]), int(cand.step[rows[0]])
            at[(i, t)] = rows
            option_steps[i].append(t)

    objective: list[tuple[pulp.LpVariable, float]] = []
    bees: list[BeeModel] = []
    n_bin = E
    for i in range(cand.n_bees):
        steps = option_steps[i]
        bm = BeeModel(energy=not bool(free[i]))
        bees.append(bm)
        harvest = {t: pulp.lpSum(x[e] for e in at[(i, t)]) for t in steps}
        gain = {t: pulp.LpAffineExpression([(x[e], float(cand.pollen[e])) for e in at[(i, t)]])
                for t in steps}
        best = {t: float(cand.pollen[at[(i, t)]].max()) for t in steps}
        if not bm.energy:
            # the load resets at every step without a harvest: track it within runs of
            # consecutive option steps only, and only where such a run could overflow
            for t in steps:
                if len(at[(i, t)]) > 1:
                    add(harvest[t] <= 1)
            for block in _runs(steps):
                if sum(best[t] for t in block) <= C:
                    for t in block:
                        objective.extend((x[e], float(cand.pollen[e])) for e in at[(i, t)])
                    continue
                load: pulp.LpAffineExpression | pulp.LpVariable = pulp.LpAffineExpression()
                for n, t in enumerate(block):
                    s = var(f"s{i}_{t}", lowBound=0, upBound=best[t])
                    objective.append((s, 1.0))
                    add(s <= gain[t])
                    add(load + s <= C)
                    if n + 1 < len(block):
                        nxt = var(f"L{i}_{t + 1}", lowBound=0, upBound=C)
                        add(nxt >= load + s - C + C * harvest[t])
                        load = nxt
        else:
            # explicit offload / recharge decisions and energy spent since the last recharge
            load = pulp.LpAffineExpression()
            spent: pulp.LpAffineExpression | pulp.LpVariable = pulp.LpAffineExpression()
            for t in range(int(cand.active[i])):
                o = var(f"o{i}_{t}", cat=pulp.LpBinary)
                r = var(f"r{i}_{t}", cat=pulp.LpBinary)
                bm.offload[t], bm.recharge[t] = o, r
                n_bin += 2
                h = harvest.get(t, pulp.LpAffineExpression())
                add(h + o + r <= 1)
                step_cost = (cost.do_nothing + (cost.harvest - cost.do_nothing) * h
                             + (cost.offload - cost.do_nothing) * o
                             + (cost.recharge - cost.do_nothing) * r)
                # the reserve kept for a recharge is spent only by the recharge
                add(spent + step_cost <= budget + cost.recharge * r)
                if (i, t) in at:
                    s = var(f"s{i}_{t}", lowBound=0, upBound=best[t])
                    objective.append((s, 1.0))
                    add(s <= gain[t])
                    add(load + s <= C)
                    stored = s
                else:
                    stored = 0
                if t + 1 < cand.active[i]:
                    nl = var(f"L{i}_{t + 1}", lowBound=0, upBound=C)
                    add(nl >= load + stored - C * o)
                    load = nl
                    nd = var(f"D{i}_{t + 1}", lowBound=0, upBound=budget)
                    add(nd >= spent + step_cost - (budget + cost.recharge) * r)
                    spent = nd

    # task-set slots: adoptions need a free slot (env.max_tasks)
    K = cfg.env.max_tasks
    for i in range(cand.n_bees):
        rows = np.flatnonzero((cand.bee == i) & cand.adopt)
        if len(rows) and own_tasks[i] + len(np.unique(cand.flower[rows])) > K:
            add(pulp.lpSum(x[e] for e in rows) <= K - int(own_tasks[i]))

    pollen = pulp.LpAffineExpression(objective)
    total = pollen
    if priority_weight and priority is not None and E:
        top = max(cfg.flowers.priorities) if high_priority is None else high_priority
        bonus = [(x[e], priority_weight * float(priority[cand.flower[e]]))
                 for e in range(E) if priority[cand.flower[e]] >= top]
        total = pollen + pulp.LpAffineExpression(bonus)
    prob.setObjective(total)
    return Model(problem=prob, x=x, cand=cand, bees=bees, pollen=pollen, n_binaries=n_bin,
                 n_constraints=n_cons)


def _runs(steps: list[int]) -> list[list[int]]:
    """Split sorted steps into runs of consecutive integers."""
    runs: list[list[int]] = []
    for t in steps:
        if runs and t == runs[-1][-1] + 1:
            runs[-1].append(t)
        else:
            runs.append([t])
    return runs
