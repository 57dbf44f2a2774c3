"""The MILP baseline (paper sec. 4.9) on the world core's rules; docs/milp.md has the model.

    from bee_sim.milp import solve_variants, SolveOptions, LiteralOptions
    results = solve_variants(cfg, scenario, ("paper", "oracle", "static"))
    literal = solve_variants(cfg, scenario, ("paper_literal",),
                             literal=LiteralOptions(capacity="overshoot", tasks="own"))

The solver (PuLP) is imported on the first solve, not with the package. `command` is the
`bee-sim milp` command line; it reads a recording only through a reader its caller passes in.
The package imports only the world library: `bee_sim.config` and `bee_sim.core`, and
`bee_sim.cliargs` for its command (tests/test_layers.py, tests/test_milp.py).
"""

from .candidates import ORACLE, PAPER, bee_columns, candidates
from .execute import PlanPolicy, execute, without_failures
from .literal import (
    CAPACITIES,
    TASK_SETS,
    LiteralOptions,
    LiteralSolution,
    literal_score,
    replay_literal,
    solve_literal,
)
from .solve import SOLVERS, MilpError, Plan, Solution, SolveOptions, solve, solver_available
from .variants import (
    DEFAULT_VARIANTS,
    PAPER_LITERAL,
    STATIC,
    VARIANTS,
    VariantResult,
    parse_variants,
    solve_variants,
)

__all__ = [
           "CAPACITIES",
           "DEFAULT_VARIANTS",
           "ORACLE",
           "PAPER",
           "PAPER_LITERAL",
           "SOLVERS",
           "STATIC",
           "TASK_SETS",
           "VARIANTS",
           "LiteralOptions",
           "LiteralSolution",
           "MilpError",
           "Plan",
           "PlanPolicy",
           "Solution",
           "SolveOptions",
           "VariantResult",
           "bee_columns",
           "candidates",
           "execute",
           "literal_score",
           "parse_variants",
           "replay_literal",
           "solve",
           "solve_literal",
           "solve_variants",
           "solver_available",
           "without_failures",
]
