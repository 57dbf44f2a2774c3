"""The MILP baseline (paper sec. 4.9) on the world core's rules; docs/milp.md has the model.

    from bee_sim.milp import solve_variants, SolveOptions
    results = solve_variants(cfg, scenario, ("paper", "oracle", "static"))

This package imports only `bee_sim.config` and `bee_sim.core` (tests/test_layers.py).
"""

from .candidates import ORACLE, PAPER, bee_columns, candidates
from .execute import PlanPolicy, execute, without_failures
from .solve import SOLVERS, MilpError, Plan, Solution, SolveOptions, solve, solver_available
from .variants import STATIC, VARIANTS, VariantResult, parse_variants, solve_variants

__all__ = ["ORACLE", "PAPER", "STATIC", "VARIANTS", "SOLVERS", "bee_columns", "candidates",
           "PlanPolicy", "execute", "without_failures", "MilpError", "Plan", "Solution",
           "SolveOptions", "solve", "solver_available", "VariantResult", "parse_variants",
           "solve_variants"]
