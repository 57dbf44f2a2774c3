"""The MILP baselines of one scenario, each checked by playing its plan in the world.

- `paper`: perfect information, no failures, each bee limited to its own task set (sec. 4.9);
- `oracle`: knows the failure steps; a bee may take its own tasks and, once bee k has failed,
  any of k's unharvested tasks: the upper bound on what a policy can harvest there;
- `static`: the paper plan played with the failures on and no retasking;
- `paper_literal`: the paper's MILP as sec. 4.9 writes it (literal.py): harvest variables
  and its five constraint families, a capacity reading, no energy and no offload.

For paper, oracle and static the value is the world's score of the executed plan, so the
tables report flowers, HD% and priorities for the baselines from the same `Score` as for the
policies. The literal model's plan is not one the world's rules give its value for, so its
`score` is built from the plan on the MILP's own terms (`literal_score`: pollen is the
literal objective) and the world's score of replaying it is `replay`, apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import Config
from ..core.scenario import Scenario
from ..core.score import Score
from .candidates import ORACLE, PAPER
from .execute import execute
from .literal import LITERAL, LiteralOptions, literal_score, replay_literal, solve_literal
from .solve import MilpError, Solution, SolveOptions, solve

STATIC = "static"
PAPER_LITERAL = LITERAL
VARIANTS = (PAPER, ORACLE, STATIC, PAPER_LITERAL)
DEFAULT_VARIANTS = (PAPER, ORACLE, STATIC)    # what `bee-sim milp` solves unless told


@dataclass(frozen=True, eq=False)
class VariantResult:
    variant: str
    score: Score              # the world's score of the executed plan (literal: see below)
    solution: Solution        # the solve behind it (the paper solve for `static`)
    matches: bool             # paper/oracle/literal: the world gave exactly the MILP's pollen
    # paper_literal only: `score` is the plan on the MILP's own terms (pollen = the literal
    # objective), `replay` the world's score of playing its harvests (None: not playable)
    replay: Score | None = None
    literal: LiteralOptions | None = None
    note: str = ""

    @property
    def pollen(self) -> float:
        return self.score.pollen

    def to_dict(self) -> dict:
        s = self.solution
        out = {"variant": self.variant, "pollen": self.pollen, "matches": self.matches,
               "status": s.status, "objective": s.objective, "bound": s.bound,
               "gap": None if math.isinf(s.gap) else s.gap,  # JSON has no infinity
               "solve_s": s.solve_s, "build_s": s.build_s}
        if self.literal is not None:
            out |= {"capacity": self.literal.capacity, "tasks": self.literal.tasks,
                    "pollen_is": "the literal MILP objective, not a world score",
                    "replay_pollen": None if self.replay is None else self.replay.pollen,
                    "replay": self.note}
        return out


def parse_variants(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """"paper,oracle" -> ("paper", "oracle"); raises MilpError on an unknown name."""
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    bad = [n for n in names if n not in VARIANTS]
    if bad or not names:
        raise MilpError(f"unknown MILP variant {bad[0] if bad else '(none)'!r}: expected a "
                        f"comma-separated subset of {', '.join(VARIANTS)}")
    return tuple(dict.fromkeys(names))


def solve_variants(cfg: Config, scenario: Scenario, variants: tuple[str, ...] = DEFAULT_VARIANTS,
                   options: SolveOptions | None = None,
                   literal: LiteralOptions | None = None) -> dict[str, VariantResult]:
    """Solve and execute the requested variants (the paper solve is shared with `static`);
    `options` default to `SolveOptions()`, `literal` (the paper_literal reading) to
    `LiteralOptions()`."""
    options = SolveOptions() if options is None else options
    out: dict[str, VariantResult] = {}
    paper = None
    if PAPER in variants or STATIC in variants:
        paper = solve(cfg, scenario, PAPER, options)
    if PAPER in variants:
        ex = execute(cfg, scenario, paper.plan, failures=False)
        out[PAPER] = VariantResult(PAPER, ex.score, paper, _same(ex.score.pollen, paper.pollen))
    if ORACLE in variants:
        oracle = solve(cfg, scenario, ORACLE, options)
        ex = execute(cfg, scenario, oracle.plan, failures=True)
        out[ORACLE] = VariantResult(ORACLE, ex.score, oracle,
                                    _same(ex.score.pollen, oracle.pollen)
                                    and ex.adopted_as_planned and ex.off_plan == 0)
    if STATIC in variants:
        ex = execute(cfg, scenario, paper.plan, failures=True, retask=False)
        out[STATIC] = VariantResult(STATIC, ex.score, paper, True)
    if PAPER_LITERAL in variants:
        lit = solve_literal(cfg, scenario, literal, options)
        replay, note = replay_literal(cfg, scenario, lit)
        out[PAPER_LITERAL] = VariantResult(
            PAPER_LITERAL, literal_score(cfg, scenario, lit), lit.solution,
            replay is not None and _same(replay.pollen, lit.objective), replay=replay,
            literal=lit.options, note=note)
    return {v: out[v] for v in variants}


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * max(1.0, abs(b))


__all__ = [
    "DEFAULT_VARIANTS",
    "ORACLE",
    "PAPER",
    "PAPER_LITERAL",
    "STATIC",
    "VARIANTS",
    "LiteralOptions",
    "MilpError",
    "SolveOptions",
    "VariantResult",
    "parse_variants",
    "solve_variants",
]
