"""The paper's MILP as written (sec. 4.9): harvest variables and its five constraint families.

The `paper` variant (model.py) is the offline optimum on the world's full rules: capacity,
offloads and energy. The paper's MILP, as sec. 4.9 states it, has none of these. It has
harvest variables h (the flower at, above or below the bee) and ah (the column just ahead),
and five constraint families:

1. inability to harvest: a bee harvests only what it reaches;
2. a bee harvests at most one flower per step;
3. a flower is harvested by at most one bee;
4. time windows: no harvest outside a flower's window; every window is hard ("all flowers
   had a hard deadline time-window", sec. 5);
5. grid consistency: a harvested flower stays harvested in every later grid replica.

Bee trajectories are fixed (one column per step, wrapping), so the replicated grids are the
list of (bee, step, flower) triples at which the flower is in reach, as in `candidates.py`.
Families 1 and 4 decide which triples exist. Families 3 and 5 together say that a flower is
harvested at most once over all bees and steps, which is one row per flower here.

The paper says nothing about capacity, so `LiteralOptions.capacity` picks a reading:

- `none`: literally the five families, no capacity;
- `total`: the pollen a bee harvests over the episode is at most C_max (no offload: a
  knapsack per bee);
- `overshoot`: a bee may start a harvest while its load is below C_max and keeps the whole
  harvest, so it ends with at most C_max plus one harvest;
- `partial`: a harvest stores only what fits, as the world's rule, but nothing is ever
  offloaded, so a bee stores at most C_max over the episode.

`LiteralOptions.tasks` says which flowers a bee may harvest: `any` (any flower it reaches;
only then can family 3 bind across bees) or `own` (its pre-computed task set, one reading of
the paper's "pre-computed assignments", and the world's rule). The default, `partial` with
`any`, is the reading closest to the paper's MILP line (docs/milp.md).

The objective is the pollen the plan's harvests count under the capacity reading. It is the
MILP's own number, not a world score: the literal model ignores energy and offloads, so its
plan is not a plan the world's rules give that value for. `replay_literal` plays the plan's
harvests in the world (failures off, no grooming) and reports what the world gave, apart.
docs/milp.md ("The paper's MILP as written") has the readings and the measured figures.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..core.actions import DO_NOTHING, HARVEST
from ..core.reach import in_reach
from ..core.scenario import Scenario
from ..core.score import Score
from .candidates import bee_columns
from .execute import execute
from .solve import (
    MilpError,
    Plan,
    Solution,
    SolveOptions,
    _make_solver,
    _status_and_bound,
    ready,
    relative_gap,
)

LITERAL = "paper_literal"
CAPACITIES = ("none", "total", "overshoot", "partial")
TASK_SETS = ("own", "any")


@dataclass(frozen=True)
class LiteralOptions:
    """Which reading of the paper's MILP to solve (module docstring)."""
    capacity: str = "partial"      # none | total | overshoot | partial
    tasks: str = "any"             # any: any flower it reaches; own: its own task set

    def check(self) -> None:
        if self.capacity not in CAPACITIES:
            raise MilpError(f"unknown capacity reading {self.capacity!r}: expected one of "
                            f"{', '.join(CAPACITIES)}")
        if self.tasks not in TASK_SETS:
            raise MilpError(f"unknown task-set reading {self.tasks!r}: expected one of "
                            f"{', '.join(TASK_SETS)}")

    @property
    def label(self) -> str:
        return f"capacity {self.capacity}, {self.tasks} task sets"


@dataclass(frozen=True, eq=False)
class LiteralOptionsList:
    """The literal model's harvest options, one row per (bee, step, flower) in reach and in
    window, with the flower's pollen."""
    bee: np.ndarray
    step: np.ndarray
    flower: np.ndarray
    pollen: np.ndarray
    n_bees: int
    n_flowers: int
    horizon: int

    def __len__(self) -> int:
        return len(self.bee)


def literal_options(scenario: Scenario, tasks: str = "own") -> LiteralOptionsList:
    """Families 1 and 4: (bee, step, flower) where the flower is in reach (the world's
    `in_reach` at the world's positions, `bee_columns`) and inside its window (every window
    hard); with `tasks="own"` only the bee's own task set. No failures: every bee acts all
    T steps, as the paper's MILP has none."""
    N, M, T, g = scenario.n_bees, scenario.n_flowers, scenario.horizon, scenario.grid
    cols = bee_columns(scenario)                                              # (N, T)
    reach = in_reach(scenario.bee_row[:, None, None], cols[:, :, None],
                     scenario.flower_row[None, None, :], scenario.flower_col[None, None, :],
                     g)                                                       # (N, T, M)
    steps = np.arange(T)[None, :, None]
    window = (scenario.t_min[None, None, :] <= steps) & (steps <= scenario.t_max[None, None, :])
    keep = reach & window & (scenario.pollen[None, None, :] > 0)
    if tasks == "own":
        keep &= (scenario.owner[None, :] == np.arange(N)[:, None])[:, None, :]
    b, t, j = np.nonzero(keep)
    return LiteralOptionsList(bee=b.astype(np.int64), step=t.astype(np.int64),
                              flower=j.astype(np.int64),
                              pollen=scenario.pollen[j].astype(np.float64),
                              n_bees=N, n_flowers=M, horizon=T)


@dataclass(frozen=True, eq=False)
class LiteralSolution:
    """A solved literal model: the `Solution` (objective = pollen = the literal objective),
    the harvest of each flower, and per bee the pollen harvested and the pollen counted."""
    options: LiteralOptions
    solution: Solution
    harvester: np.ndarray     # (M,) bee that harvests the flower, or -1
    harvest_step: np.ndarray  # (M,) step of that harvest, or -1
    gained: np.ndarray        # (N,) pollen of the bee's harvests, whole
    counted: np.ndarray       # (N,) what the capacity reading counts of it

    @property
    def objective(self) -> float:
        return self.solution.pollen


def counted_pollen(harvests: list[tuple[int, float]], capacity: float, reading: str
                   ) -> float | None:
    """What one bee's harvests [(step, pollen)] count under a capacity reading, or None if
    the reading forbids them. The reference the MILP is tested against (brute force)."""
    gains = [p for _, p in sorted(harvests)]
    total = float(sum(gains))
    if reading == "none":
        return total
    if reading == "total":
        return total if total <= capacity + 1e-6 * max(1.0, capacity) else None
    if reading == "partial":
        return min(total, float(capacity))
    load = 0.0
    for p in gains:                       # overshoot
        if load >= capacity:
            return None
        load += p
    return load


def build_literal(cfg: Config, opts: LiteralOptionsList, capacity: str):
    """The PuLP problem of the literal model under a capacity reading. Returns (problem,
    x, pollen expression, rows added, binaries)."""
    import pulp  # optional and slow to import (solve.py's docstring)
    prob = pulp.LpProblem(f"bee_{LITERAL}_{capacity}", pulp.LpMaximize)
    E = len(opts)
    x = [prob.add_variable(f"x{e}", cat=pulp.LpBinary) for e in range(E)]
    C = float(cfg.bee.capacity)
    integral = bool(np.all(opts.pollen == np.round(opts.pollen))) and round(C) == C
    n_rows = 0
    n_bin = E

    def add(constraint) -> None:
        nonlocal n_rows
        prob.addConstraint(constraint)
        n_rows += 1

    def groups(key: np.ndarray) -> list[np.ndarray]:
        if not len(key):
            return []
        order = np.lexsort((opts.step, key))
        return np.split(order, np.flatnonzero(np.diff(key[order])) + 1)

    # families 3 and 5: a flower is harvested at most once, by one bee, in one replica
    for rows in groups(opts.flower):
        if len(rows) > 1:
            add(pulp.lpSum(x[e] for e in rows) <= 1)
    # family 2: one harvest per bee per step
    for rows in groups(opts.bee * opts.horizon + opts.step):
        if len(rows) > 1:
            add(pulp.lpSum(x[e] for e in rows) <= 1)

    terms: list[tuple[pulp.LpVariable, float]] = []
    below = float(np.ceil(C) - 1) if integral else C - 1e-6 * max(1.0, C)  # "load < C_max"
    for i in range(opts.n_bees):
        rows = np.flatnonzero(opts.bee == i)
        if not len(rows):
            continue
        flowers, first = np.unique(opts.flower[rows], return_index=True)
        value = opts.pollen[rows][first]                 # each of the bee's flowers once
        binds = {"none": False, "total": value.sum() > C, "partial": value.sum() > C,
                 "overshoot": value.sum() - value.min() > below}[capacity]
        if not binds:
            terms.extend((x[e], float(opts.pollen[e])) for e in rows)
            continue
        # y_j: the bee harvests flower j (at one of its steps). The capacity rows are
        # knapsacks over the bee's flowers: on y, not on the many x of a flower, so the
        # solver's knapsack cuts see them (CBC proves the overshoot optimum in 0.1 s
        # where the rows on x took minutes)
        y, harvested = {}, []
        for j, v in zip(flowers, value, strict=True):
            mine = rows[opts.flower[rows] == j]
            y[j] = prob.add_variable(f"y{i}_{j}", cat=pulp.LpBinary)
            add(y[j] == pulp.lpSum(x[e] for e in mine))
            harvested.append((y[j], float(v)))
        n_bin += len(y)
        if capacity == "partial":
            s = prob.add_variable(f"s{i}", lowBound=0, upBound=C)   # stored: what fits
            add(s <= pulp.LpAffineExpression(harvested))
            terms.append((s, 1.0))
            continue
        terms.extend(harvested)
        if capacity == "total":
            add(pulp.LpAffineExpression(harvested) <= C)
            continue
        # overshoot: z_e marks the bee's last harvest, the one that may overshoot. Every
        # other harvest fits below C_max (so each starts with its load below C_max), and
        # no harvest follows the marked one (h_t + the marks before t <= 1)
        z = {e: prob.add_variable(f"z{e}", cat=pulp.LpBinary) for e in rows}
        n_bin += len(z)
        for e in rows:
            add(z[e] <= x[e])
        knap = list(harvested)
        for j, v in zip(flowers, value, strict=True):
            mine = rows[opts.flower[rows] == j]
            w = prob.add_variable(f"w{i}_{j}", cat=pulp.LpBinary)
            n_bin += 1
            add(w == pulp.lpSum(z[e] for e in mine))
            knap.append((w, -float(v)))
        add(pulp.LpAffineExpression(knap) <= below)
        marked: pulp.LpAffineExpression | pulp.LpVariable = pulp.LpAffineExpression()
        steps = np.unique(opts.step[rows])
        for n, t in enumerate(steps):
            at = rows[opts.step[rows] == t]
            if n:
                add(pulp.lpSum(x[e] for e in at) + marked <= 1)
            if n + 1 < len(steps):
                nxt = prob.add_variable(f"D{i}_{t}", lowBound=0, upBound=1)
                add(nxt == marked + pulp.lpSum(z[e] for e in at))
                marked = nxt
    pollen = pulp.LpAffineExpression(terms)
    prob.setObjective(pollen)
    return prob, x, pollen, n_rows, n_bin


def solve_literal(cfg: Config, scenario: Scenario, literal: LiteralOptions | None = None,
                  options: SolveOptions | None = None) -> LiteralSolution:
    """Build and solve the literal model of one scenario (`literal` defaults to
    `LiteralOptions()`, `options` to `SolveOptions()`; only its solver, time limit, gap and
    threads apply)."""
    literal = LiteralOptions() if literal is None else literal
    literal.check()
    options = ready(options)
    t0 = time.perf_counter()
    opts = literal_options(scenario, literal.tasks)
    # with own task sets no constraint couples two bees (a flower's options are all its
    # owner's), so each bee is a problem of its own: the same optimum, far easier to prove
    parts = ([np.flatnonzero(opts.bee == i) for i in range(opts.n_bees)]
             if literal.tasks == "own" else [np.arange(len(opts))])
    chosen = np.zeros(len(opts), dtype=bool)
    statuses, bound, build_s, solve_s = [], 0.0, time.perf_counter() - t0, 0.0
    n_vars = n_rows = n_bin = 0
    for rows in parts:
        if not len(rows):
            continue
        got = _solve_part(cfg, _subset(opts, rows), literal.capacity, options)
        chosen[rows] = got["chosen"]
        statuses.append(got["status"])
        bound += got["bound"]
        build_s += got["build_s"]
        solve_s += got["solve_s"]
        n_vars += got["n_vars"]
        n_rows += got["n_rows"]
        n_bin += got["n_bin"]
    status = "optimal" if all(s == "optimal" for s in statuses) else "time limit"
    if literal.capacity == "partial":
        chosen &= ~_stores_nothing(opts, chosen, float(cfg.bee.capacity))
    eb, et, ef = opts.bee[chosen], opts.step[chosen], opts.flower[chosen]
    if np.unique(et * opts.n_bees + eb).size != eb.size or np.unique(ef).size != ef.size:
        raise MilpError("the solver returned a plan that breaks one harvest per step or one "
                        "harvest per flower")
    N, M, T = opts.n_bees, opts.n_flowers, opts.horizon
    harvester = np.full(M, -1, dtype=np.int64)
    harvest_step = np.full(M, -1, dtype=np.int64)
    harvester[ef], harvest_step[ef] = eb, et
    C = float(cfg.bee.capacity)
    gained = np.zeros(N)
    counted = np.zeros(N)
    for i in range(N):
        mine = [(int(t), float(scenario.pollen[j])) for t, j in zip(et[eb == i], ef[eb == i],
                                                                   strict=True)]
        gained[i] = sum(p for _, p in mine)
        got = counted_pollen(mine, C, literal.capacity)
        if got is None:
            raise MilpError(f"the solver returned a plan that breaks the {literal.capacity} "
                            f"capacity reading (bee {i})")
        counted[i] = got
    objective = float(counted.sum())
    bound = objective if status == "optimal" else max(bound, objective)
    gap = relative_gap(bound, objective)
    kind = np.full((T, N), DO_NOTHING, dtype=np.int64)
    flower = np.full((T, N), -1, dtype=np.int64)
    kind[et, eb], flower[et, eb] = HARVEST, ef
    plan = Plan(variant=LITERAL, kind=kind, flower=flower)
    solution = Solution(variant=LITERAL, solver=options.solver, status=status,
                        objective=objective, pollen=objective, bound=bound, gap=gap,
                        build_s=build_s, solve_s=solve_s, tiebreak_s=0.0,
                        n_vars=n_vars, n_binaries=n_bin, n_constraints=n_rows,
                        plan=plan)
    return LiteralSolution(options=literal, solution=solution, harvester=harvester,
                           harvest_step=harvest_step, gained=gained, counted=counted)


def _stores_nothing(opts: LiteralOptionsList, chosen: np.ndarray, capacity: float
                    ) -> np.ndarray:
    """Partial reading: the chosen harvests a bee makes once its load is already C_max. They
    store nothing, so leaving them out of the plan changes no pollen, and they are not
    counted as harvested flowers."""
    idle = np.zeros_like(chosen)
    for i in range(opts.n_bees):
        rows = np.flatnonzero(chosen & (opts.bee == i))
        load = 0.0
        for e in rows[np.argsort(opts.step[rows], kind="stable")]:
            if load >= capacity:
                idle[e] = True
            load += opts.pollen[e]
    return idle


def _subset(opts: LiteralOptionsList, rows: np.ndarray) -> LiteralOptionsList:
    return dataclasses.replace(opts, bee=opts.bee[rows], step=opts.step[rows],
                               flower=opts.flower[rows], pollen=opts.pollen[rows])


def _solve_part(cfg: Config, opts: LiteralOptionsList, capacity: str,
                options: SolveOptions) -> dict:
    """Solve one independent part of the literal model (one bee, or all of them)."""
    import pulp  # optional and slow to import (solve.py's docstring)
    t0 = time.perf_counter()
    prob, x, pollen, n_rows, n_bin = build_literal(cfg, opts, capacity)
    build_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bee_milp_") as tmp:
        log_path = os.path.join(tmp, "cbc.log")
        solver = _make_solver(options.solver, options, log_path)
        if isinstance(solver, pulp.LpSolver_CMD):
            solver.tmpDir = tmp  # CBC's files go here, and go with it
        t1 = time.perf_counter()
        try:
            prob.solve(solver)
        except pulp.PulpSolverError as exc:
            raise MilpError(f"{options.solver}: {str(exc).splitlines()[0]}") from exc
        status, raw = _status_and_bound(prob, n_bin > 0, options.solver, log_path)
        solve_s = time.perf_counter() - t1
    value = float(pulp.value(pollen) or 0.0)
    C = float(cfg.bee.capacity)
    integral = bool(np.all(opts.pollen == np.round(opts.pollen))) and round(C) == C
    if status == "optimal":
        bound = value
    else:
        # HiGHS reports the bound of the minimisation PuLP hands it (the sign flipped), as
        # CBC's log does
        bound = max(value, value if raw is None else abs(raw))
        if integral and np.floor(bound + 1e-6) <= value + 1e-6:
            status, bound = "optimal", value    # integer pollen: no better plan exists
    return {"chosen": np.array([(v.varValue or 0.0) > 0.5 for v in x], dtype=bool),
            "status": status, "bound": bound, "build_s": build_s, "solve_s": solve_s,
            "n_vars": prob.numVariables(), "n_rows": n_rows, "n_bin": n_bin}


def literal_score(cfg: Config, scenario: Scenario, lit: LiteralSolution) -> Score:
    """A `Score` of the literal plan on the MILP's own terms: pollen is the literal objective,
    flowers and HD% are the planned harvests (all inside their windows), `pollen_lost` the
    harvested pollen the capacity reading does not count (partial only). There are no
    failures and no reward: the plan is not played, so `reward` is 0 and `steps` is T."""
    harvested = lit.harvester >= 0
    levels = np.searchsorted(np.asarray(cfg.flowers.priorities), scenario.priority)
    n_levels = len(cfg.flowers.priorities)
    return Score(
        pollen=lit.objective,
        pollen_available=float(scenario.pollen.sum()),
        pollen_lost=float(lit.gained.sum() - lit.counted.sum()) if lit.options.capacity ==
        "partial" else 0.0,
        flowers=int(harvested.sum()),
        flowers_total=scenario.n_flowers,
        hard_in_window=int((harvested & scenario.hard).sum()),
        hard_total=int(scenario.hard.sum()),
        priorities=tuple(cfg.flowers.priorities),
        priority_harvested=tuple(int(v) for v in np.bincount(levels[harvested],
                                                             minlength=n_levels)),
        priority_available=tuple(int(v) for v in np.bincount(levels, minlength=n_levels)),
        failures_stochastic=0, failures_energy=0, failures_lost=0,
        orphans=0, orphans_adopted=0, orphans_harvested=0, claims_rejected=0,
        invalid_actions=0, late_harvests=0,
        unreachable=int(scenario.unreachable().sum()),
        reward=0.0, steps=scenario.horizon,
    )


def replay_literal(cfg: Config, scenario: Scenario, lit: LiteralSolution
                   ) -> tuple[Score | None, str]:
    """Play the literal plan's harvests in the world (failures off, no grooming, so nothing
    is offloaded) and return (the world's score, what was replayed). With `any` task sets
    each harvested flower is first moved into its harvester's task set (the other flowers
    fill the free slots); where a bee's planned flowers do not fit `env.max_tasks` slots,
    the plan cannot be replayed and the score is None."""
    owner = scenario.owner.copy()
    note = "harvests only, no offloads, failures off"
    if lit.options.tasks == "any":
        owner = _owners_for(lit.harvester, scenario.owner, cfg.env.max_tasks)
        if owner is None:
            return None, "not replayed: a bee plans more than env.max_tasks flowers"
        moved = int(((lit.harvester >= 0) & (owner != scenario.owner)).sum())
        note += f"; {moved} flowers moved into their harvester's task set"
    scen = dataclasses.replace(scenario, owner=owner)
    ex = execute(cfg, scen, lit.solution.plan, failures=False, retask=False)
    if ex.off_plan:
        note += f"; {ex.off_plan} planned harvests not in a task set"
    return ex.score, note


def _owners_for(harvester: np.ndarray, owner: np.ndarray, slots: int) -> np.ndarray | None:
    """Owners with every harvested flower in its harvester's task set and at most `slots`
    flowers per bee (unharvested flowers keep their owner where it has room)."""
    n = max(int(owner.max()) + 1, int(harvester.max()) + 1)
    new = np.where(harvester >= 0, harvester, -1)
    count = np.bincount(new[new >= 0], minlength=n)
    if (count > slots).any():
        return None
    for j in np.flatnonzero(new < 0):
        b = int(owner[j]) if count[owner[j]] < slots else int(count.argmin())
        if count[b] >= slots:
            return None
        new[j] = b
        count[b] += 1
    return new


__all__ = [
    "CAPACITIES",
    "LITERAL",
    "TASK_SETS",
    "LiteralOptions",
    "LiteralSolution",
    "counted_pollen",
    "literal_options",
    "literal_score",
    "replay_literal",
    "solve_literal",
]
