"""Solve the MILP with CBC (PuLP's bundled binary) or HiGHS, and read back a plan.

`solve(cfg, scenario, variant)` returns a `Solution`: the objective, the solver's bound, the
relative gap, the times, and the `Plan` (the action of every bee at every step). A solver
that is not available, or a solve that finds no plan, is a `MilpError` with a one-line
message.

PuLP (and HiGHS's highspy) are imported by the functions that run a solver, not with the
package: they are optional dependencies, slow to import, and the world library, `bee-sim
episode` and the study's tables need neither. Without PuLP no solver is available.
"""

from __future__ import annotations

import functools
import math
import os
import re
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..config import Config
from ..core.actions import DO_NOTHING, GROOM_OFFLOAD, GROOM_RECHARGE, HARVEST
from ..core.scenario import Scenario
from .candidates import ORACLE, PAPER, candidates
from .model import Model, build

if TYPE_CHECKING:
    import pulp

SOLVERS = ("cbc", "highs")


class MilpError(ValueError):
    """A MILP that cannot be solved as asked; the message is one line."""


@dataclass(frozen=True)
class SolveOptions:
    solver: str = "cbc"
    time_limit: float | None = 60.0    # seconds; None: no limit
    gap: float = 0.0                   # relative gap at which the solver may stop
    threads: int | None = None         # None: the solver's default
    priority_weight: float = 0.0       # lambda of eq. 2 (0: pollen only, the default)
    early: bool = True                 # paper: the earliest-harvesting of the optimal plans

    def check(self) -> None:
        if self.solver not in SOLVERS:
            raise MilpError(f"unknown solver {self.solver!r}: expected one of "
                            f"{', '.join(SOLVERS)}")
        if self.time_limit is not None and self.time_limit <= 0:
            raise MilpError(f"time limit must be positive, got {self.time_limit}")
        if not 0 <= self.gap < 1:
            raise MilpError(f"gap must be in [0, 1), got {self.gap}")


@dataclass(frozen=True, eq=False)
class Plan:
    """What every bee does at every step: `kind` (T, N) is DO_NOTHING, GROOM_OFFLOAD,
    GROOM_RECHARGE or HARVEST; `flower` (T, N) the flower of a harvest (-1 otherwise);
    `adopter` maps each orphan the plan harvests to the bee that must claim it."""
    variant: str
    kind: np.ndarray
    flower: np.ndarray
    adopter: dict[int, int] = field(default_factory=dict)

    @property
    def harvests(self) -> int:
        return int((self.kind == HARVEST).sum())


@dataclass(frozen=True, eq=False)
class Solution:
    variant: str
    solver: str
    status: str               # "optimal", "time limit" (a plan, maybe not optimal)
    objective: float          # the solver's objective value (pollen unless priority_weight)
    pollen: float             # the pollen part of the objective
    bound: float              # the solver's best bound on the objective
    gap: float                # relative_gap(bound, objective); inf: no plan
    build_s: float
    solve_s: float            # the optimisation itself
    tiebreak_s: float         # the paper plan's second stage (earliest optimal plan), if run
    n_vars: int
    n_binaries: int
    n_constraints: int
    plan: Plan

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in (
            "variant", "solver", "status", "objective", "pollen", "bound", "gap", "build_s",
            "solve_s", "tiebreak_s", "n_vars", "n_binaries", "n_constraints")} | {"harvests":
                                                                      self.plan.harvests}


def solver_available(name: str) -> bool:
    """Whether PuLP is installed and can run this solver here."""
    try:
        solver = _make_solver(name, SolveOptions(solver=name), None)
    except ImportError:
        return False
    return solver.available()


def ready(options: SolveOptions | None) -> SolveOptions:
    """`options` (default `SolveOptions()`), checked, with their solver available here."""
    options = SolveOptions() if options is None else options
    options.check()
    if not solver_available(options.solver):
        raise MilpError(f"solver {options.solver} is not available here (PuLP: "
                        f"{', '.join(_available_solvers()) or 'none'})")
    return options


def solve(cfg: Config, scenario: Scenario, variant: str,
          options: SolveOptions | None = None) -> Solution:
    """Build and solve the `variant` MILP ("paper" or "oracle") of one scenario; `options`
    default to `SolveOptions()`."""
    options = ready(options)
    import pulp  # optional and slow to import (see the module's docstring)
    t0 = time.perf_counter()
    cand = candidates(cfg, scenario, variant)
    own = np.bincount(scenario.owner, minlength=scenario.n_bees)
    model = build(cfg, cand, own, priority=scenario.priority,
                  priority_weight=options.priority_weight)
    build_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bee_milp_") as tmp:
        log_path = os.path.join(tmp, "cbc.log")
        solver = _make_solver(options.solver, options, log_path)
        if isinstance(solver, pulp.LpSolver_CMD):
            solver.tmpDir = tmp  # CBC's model and solution files go here, and go with it
        t1 = time.perf_counter()
        try:
            model.problem.solve(solver)
        except pulp.PulpSolverError as exc:
            raise MilpError(f"{options.solver}: {str(exc).splitlines()[0]}") from exc
        status, bound = _status_and_bound(model.problem, model.n_binaries > 0, options.solver,
                                          log_path)
        objective = float(pulp.value(model.problem.objective) or 0.0)
        pollen = float(pulp.value(model.pollen) or 0.0)
        solve_s = time.perf_counter() - t1
        tiebreak_s = 0.0
        if options.early and variant == PAPER and status == "optimal" and model.x:
            _earliest_among_optimal(model, objective, solver, options.solver, log_path)
            tiebreak_s = time.perf_counter() - t1 - solve_s
    if bound is None or (status == "optimal" and bound < objective):
        bound = objective
    gap = relative_gap(bound, objective)
    return Solution(variant=variant, solver=options.solver, status=status,
                    objective=objective, pollen=pollen, bound=bound, gap=gap,
                    build_s=build_s, solve_s=solve_s, tiebreak_s=tiebreak_s,
                    n_vars=model.problem.numVariables(),
                    n_binaries=model.n_binaries, n_constraints=model.n_constraints,
                    plan=extract_plan(cfg, scenario, model))



def relative_gap(bound: float, objective: float) -> float:
    """The gap relative to the plan, as CPLEX and Gurobi give it; a plan of 0 under a positive
    bound has an unbounded gap (inf), not a huge number."""
    if objective:
        return max(bound - objective, 0.0) / abs(objective)
    return math.inf if bound > 0 else 0.0

def _earliest_among_optimal(model: Model, objective: float, solver: pulp.LpSolver,
                            name: str, log_path: str) -> None:
    """Second stage: among the optimal plans, the one whose harvests come earliest
    (maximise the sum of T - t over harvests, objective held at its optimum).

    The paper plan is optimal whichever optimum the solver returns, but the static
    variant plays it with failures, and its value depends on which one: a plan that
    harvests early loses less to a failure. This tie-break makes that value a property of
    the scenario rather than of the solver. If the second stage finds nothing, the first
    stage's plan stays.

    The second stage is a problem of its own: the first's constraints in the same order
    (so the same row names), the optimum held by one more row, and the earliness
    objective. The first problem is left as it was, objective included.
    """
    import pulp  # optional and slow to import (see the module's docstring)
    prob = model.problem
    kept = {v.name: v.varValue for v in prob.variables()}
    first = prob.objective
    T = model.cand.horizon
    stage = pulp.LpProblem(prob.name, prob.sense)
    for constraint in prob.constraints():
        stage.addConstraint(constraint)
    stage.addConstraint(first >= objective - 1e-6 * max(1.0, abs(objective)), "hold_optimum")
    stage.setObjective(pulp.LpAffineExpression(
        [(x, float(T - t) / T) for x, t in zip(model.x, model.cand.step, strict=True)]))
    try:
        stage.solve(solver)
        _status_and_bound(stage, model.n_binaries > 0, name, log_path)
        ok = pulp.value(first) >= objective - 1e-6 * max(1.0, abs(objective))
    except (MilpError, pulp.PulpSolverError):
        ok = False
    if not ok:
        for v in prob.variables():
            v.varValue = kept.get(v.name)


def _available_solvers() -> list[str]:
    import pulp  # optional and slow to import (see the module's docstring)
    return pulp.listSolvers(onlyAvailable=True)


def _make_solver(name: str, options: SolveOptions, log_path: str | None) -> pulp.LpSolver:
    import pulp  # optional and slow to import (see the module's docstring)
    kw = {"msg": False, "timeLimit": options.time_limit, "gapRel": options.gap,
          "threads": options.threads}
    if name == "cbc":
        with warnings.catch_warnings():  # PuLP 3.3 warns that 4.0 unbundles CBC; we pin 3.3
            warnings.simplefilter("ignore", DeprecationWarning)
            return pulp.PULP_CBC_CMD(logPath=log_path, **kw)
    if name == "highs":
        return _bulk_highs()(**kw)
    raise MilpError(f"unknown solver {name!r}: expected one of {', '.join(SOLVERS)}")



@functools.cache  # one class, made on first use (PuLP and highspy load late)
def _bulk_highs() -> type:
    """PuLP's HiGHS, handing the model over in three array calls rather than PuLP's one call
    per column and per row: at `large_160`'s 2 million columns those calls took five times
    the solver's own time limit (docs/milp.md, "The larger worlds")."""
    import highspy
    import pulp

    class BulkHiGHS(pulp.HiGHS):
        def buildSolverModel(self, lp: pulp.LpProblem) -> None:
            inf, h = highspy.kHighsInf, lp.solverModel
            sign = -1.0 if lp.sense == pulp.LpMaximize else 1.0
            cols = lp.variables()
            for i, var in enumerate(cols):
                var.index = i
            lower = np.array([-inf if v.lowBound is None else v.lowBound for v in cols], float)
            upper = np.array([inf if v.upBound is None else v.upBound for v in cols], float)
            cost = np.array([sign * lp.objective.get(v, 0.0) for v in cols], float)
            h.addCols(len(cols), cost, lower, upper, 0, np.zeros(0, np.int32),
                      np.zeros(0, np.int32), np.zeros(0))
            if self.mip:
                ints = np.array([v.index for v in cols if v.cat == pulp.LpInteger],
                                np.int32)
                kind = np.full(len(ints), int(highspy.HighsVarType.kInteger), np.uint8)
                h.changeColsIntegrality(len(ints), ints, kind)
            rows = list(lp._constraints.values())
            starts, index, value = [0], [], []
            row_lo, row_hi = np.empty(len(rows)), np.empty(len(rows))
            for i, con in enumerate(rows):
                con.index = i
                for var, coef in con.items():
                    if coef != 0:
                        index.append(var.index)
                        value.append(coef)
                starts.append(len(index))
                lo, hi = con.getLb(), con.getUb()
                row_lo[i] = -inf if lo is None else lo
                row_hi[i] = inf if hi is None else hi
            h.addRows(len(rows), row_lo, row_hi, len(index), np.array(starts[:-1], np.int32),
                      np.array(index, np.int32), np.array(value, float))

    return BulkHiGHS

_CBC_RESULT = re.compile(r"^Result - (.*)$", re.MULTILINE)
_CBC_BOUND = re.compile(r"^(?:Lower|Upper) bound:\s+(-?[0-9.eE+-]+)", re.MULTILINE)


def _status_and_bound(prob: pulp.LpProblem, binaries: bool, solver: str,
                      log_path: str) -> tuple[str, float | None]:
    """("optimal" | "time limit", best bound) of the solved `prob`; raises MilpError if the
    solve produced no plan. `binaries`: whether the problem has integer variables (HiGHS
    reports a MIP bound only then)."""
    import pulp  # optional and slow to import (see the module's docstring)
    if pulp.LpStatus[prob.status] != "Optimal" or prob.sol_status not in (
            pulp.LpSolutionOptimal, pulp.LpSolutionIntegerFeasible):
        raise MilpError(f"{solver}: no plan found (status {pulp.LpStatus[prob.status]}); "
                        f"raise the time limit")
    if solver == "highs":
        import highspy  # optional, as PuLP
        h = prob.solverModel
        info = h.getInfo()
        optimal = h.getModelStatus() == highspy.HighsModelStatus.kOptimal
        # PuLP hands HiGHS the maximisation as a minimisation of -objective: the bound comes
        # back with that sign (the objective is pollen, never negative)
        bound = abs(float(info.mip_dual_bound)) if binaries else None
        if bound is not None and not np.isfinite(bound):
            bound = None
        return ("optimal" if optimal else "time limit"), bound
    log = Path(log_path)
    text = log.read_text() if log.exists() else ""
    result = _CBC_RESULT.search(text)
    optimal = prob.sol_status == pulp.LpSolutionOptimal and (
        result is None or result.group(1).startswith("Optimal"))
    found = _CBC_BOUND.search(text)
    bound = None
    if found:
        # CBC minimises -objective for a maximisation and prints its own bound's sign
        bound = abs(float(found.group(1)))
    return ("optimal" if optimal else "time limit"), bound


def extract_plan(cfg: Config, scenario: Scenario, model: Model) -> Plan:
    """The action table of the solution. Where energy is not modelled the bee offloads at
    the first step without a harvest after each run of harvests (the MILP assumes the load
    is empty again there; other offloads would change nothing)."""
    cand = model.cand
    T, N = scenario.horizon, scenario.n_bees
    kind = np.full((T, N), DO_NOTHING, dtype=np.int64)
    flower = np.full((T, N), -1, dtype=np.int64)
    chosen = np.array([(v.varValue or 0.0) > 0.5 for v in model.x], dtype=bool)
    eb, et, ef = cand.bee[chosen], cand.step[chosen], cand.flower[chosen]
    if np.unique(et * N + eb).size != eb.size or np.unique(ef).size != ef.size:
        raise MilpError("the solver returned a plan that breaks one action per step or one "
                        "harvest per flower")
    kind[et, eb] = HARVEST
    flower[et, eb] = ef
    adopter = {int(f): int(b) for f, b in zip(ef, eb, strict=True)
               if cand.variant == ORACLE and scenario.owner[f] != b}
    idle_is_cheaper = cfg.bee.cost.do_nothing <= cfg.bee.cost.offload
    for i, bm in enumerate(model.bees):
        if bm.energy:
            carrying = False
            for t in range(int(cand.active[i])):
                o, r = bm.offload.get(t), bm.recharge.get(t)
                if kind[t, i] == HARVEST:
                    carrying = True
                elif r is not None and (r.varValue or 0) > 0.5:
                    kind[t, i] = GROOM_RECHARGE
                elif o is not None and (o.varValue or 0) > 0.5:
                    # an offload with an empty load is not allowed (the world idles there);
                    # the model may plan one where it costs nothing it needs
                    if carrying or not idle_is_cheaper:
                        kind[t, i] = GROOM_OFFLOAD
                    carrying = False
            continue
        carrying = False
        for t in range(int(cand.active[i])):
            if kind[t, i] == HARVEST:
                carrying = True
            elif carrying:
                kind[t, i] = GROOM_OFFLOAD
                carrying = False
    return Plan(variant=cand.variant, kind=kind, flower=flower, adopter=adopter)
