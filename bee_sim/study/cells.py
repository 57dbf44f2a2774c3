"""One cell of the study: one model at one horizon, over every scenario and run.

A policy cell plays `runs` batched episodes (one per run, each over all the cell's held-out
scenarios in one `World`), the policy reseeded per run. A MILP cell solves the requested
variants once per scenario (they are deterministic, so runs would repeat them). Each cell
returns plain per-instance records, which the runner caches as JSON under a key that changes
whenever anything that decides the records changes, and only then: the world config at the
cell's horizon, the model, the seeds, the runs, the MILP options, the weights of a learned
model, and the source of the rules and of the model. The learners' own settings
(config/learners.yaml) decide no cell: a learned model is its checkpoint.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bee_agents.config import default_checkpoint

from ..config import Config
from ..core import Scenario, World, generate, play
from ..core.score import Score
from ..milp import SolveOptions, solve_variants
from ..policies import make_policy, takes_checkpoint
from .spec import Experiment

CACHE_VERSION = 1
MILP = "milp"


@dataclass(frozen=True, order=True)
class Cell:
    model: str       # a policy name, or "milp" for every MILP variant of the horizon
    horizon: int

    @property
    def id(self) -> str:
        return f"{self.model}-T{self.horizon}"


def scenario_seeds(exp: Experiment) -> list[int]:
    """The held-out scenario seeds of every cell (the same at every horizon)."""
    return [exp.seed + k for k in range(exp.scenarios)]


def run_seed(exp: Experiment, run: int) -> int:
    """The policy seed of run `run`, a stream apart from the scenario seeds."""
    return int(np.random.SeedSequence([exp.seed, run, 0xBEE]).generate_state(1)[0])


def record(model: str, horizon: int, seed: int, run: int, score: Score,
           **extra: Any) -> dict[str, Any]:
    """The per-instance numbers the tables and the figure need, from the world's Score."""
    return {"model": model, "horizon": horizon, "scenario": seed, "run": run,
            "pollen": score.pollen, "pollen_available": score.pollen_available,
            "pollen_lost": score.pollen_lost, "flowers": score.flowers,
            "hd_percent": score.hd_percent, "efficiency": score.efficiency,
            "hard_in_window": score.hard_in_window, "hard_total": score.hard_total,
            "priorities": list(score.priorities),
            "priority_harvested": list(score.priority_harvested),
            "priority_available": list(score.priority_available),
            "failures": score.failures, "failures_energy": score.failures_energy,
            "orphans": score.orphans, "orphans_adopted": score.orphans_adopted,
            "orphans_harvested": score.orphans_harvested,
            "invalid_actions": score.invalid_actions, **extra}


def run_cell(exp: Experiment, cell: Cell) -> list[dict[str, Any]]:
    """Every record of `cell` (runs in a worker process)."""
    cfg = exp.env(cell.horizon)
    scenarios = [generate(cfg, s) for s in scenario_seeds(exp)]
    if cell.model == MILP:
        return _milp_cell(exp, cfg, scenarios, cell)
    policy = make_policy(cell.model, cfg, seed=run_seed(exp, 0),
                         checkpoint=exp.checkpoint(cell.model))
    out = []
    for r in range(exp.runs):
        policy.reset(run_seed(exp, r))
        world = play(World(cfg, scenarios), policy)
        out.extend(record(cell.model, cell.horizon, s.seed, r, world.score(k))
                   for k, s in enumerate(scenarios))
    return out


def _milp_cell(exp: Experiment, cfg: Config, scenarios: list[Scenario],
               cell: Cell) -> list[dict[str, Any]]:
    opts = SolveOptions(solver=exp.milp.solver, time_limit=exp.milp.time_limit,
                        gap=exp.milp.gap, threads=1)
    out = []
    for s in scenarios:
        for variant, res in solve_variants(cfg, s, exp.milp_variants, opts).items():
            sol = res.solution
            out.append(record(f"milp_{variant}", cell.horizon, s.seed, 0, res.score,
                              status=sol.status, objective=sol.objective, bound=sol.bound,
                              gap=sol.gap, solve_s=sol.solve_s, matches=res.matches))
    return out


def cell_key(exp: Experiment, cell: Cell, checkpoint_digest: str | None = None) -> str:
    """What decides a cell's records: the world config at its horizon, the model, the seeds,
    the runs, the MILP options and variants (MILP cells) or the weights (learned models)."""
    parts: dict[str, Any] = {"version": CACHE_VERSION, "config": exp.env(cell.horizon).to_dict(),
                             "model": cell.model, "seeds": scenario_seeds(exp)}
    if cell.model == MILP:
        parts["milp"] = [exp.milp.solver, exp.milp.time_limit, exp.milp.gap,
                         list(exp.milp_variants)]
    else:
        parts["runs"] = [run_seed(exp, r) for r in range(exp.runs)]
    if checkpoint_digest:
        parts["weights"] = checkpoint_digest
    parts["code"] = code_digest(cell.model)
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def code_digest(model: str) -> str:
    """A digest of the source that decides a cell's records (the schema and the world config
    it reads, the rules, this module, and the policy or the MILP, plus the learner packages
    for a learned model), so editing any of it re-runs the cells it affects."""
    root = Path(__file__).resolve().parents[1]          # bee_sim/
    parts = [root / "schema.py", root / "config.py", root / "core", Path(__file__)]
    if model == MILP:
        parts.append(root / "milp")
    else:
        parts.append(root / "policies.py")
        if takes_checkpoint(model):
            parts += [root.parent / "bee_agents", root.parent / "bee_retask"]
    h = hashlib.sha256()
    for part in parts:
        files = sorted(part.rglob("*.py")) if part.is_dir() else [part]
        for f in files:
            if f.is_file():
                h.update(f.name.encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:20]


def checkpoint_digest(exp: Experiment, model: str) -> str | None:
    """A digest of a learned model's weights file, so new weights invalidate its cells."""
    if not takes_checkpoint(model):
        return None
    path = exp.checkpoint(model)
    if path is None:
        path = str(default_checkpoint(model))
    p = Path(path)
    if not p.is_file():
        return None
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:20]
