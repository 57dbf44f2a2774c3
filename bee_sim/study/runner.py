"""Run the cells of a study in parallel, cache each finished cell, and show progress.

Cells run in worker processes (spawned, one per core by default), largest horizons first so
the long cells start early. Each finished cell is written at once to
`<run folder>/cells/<model>-T<horizon>.json` (atomically), with the key of what decided it; a
cell whose file holds the current key is not run again, so an interrupted study resumes where
it stopped, and changing the world config, the seeds or the weights re-runs exactly the cells
affected.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..milp import MilpError, solver_available
from ..policies import BUILTIN, make_policy, takes_checkpoint
from .cells import MILP, Cell, cell_key, checkpoint_digest, run_cell
from .ray_backend import run_on_ray
from .spec import Experiment


@dataclass
class StudyRun:
    records: list[dict[str, Any]]
    skipped: dict[str, str]              # model -> why it was left out
    cells_run: int
    cells_cached: int
    wall_s: float
    workers: int
    cell_seconds: dict[str, float] = field(default_factory=dict)
    backend: str = "local"
    nodes: dict[str, int] = field(default_factory=dict)  # Ray: cells run on each node


def available(exp: Experiment, model: str) -> str | None:
    """None if `model` can be built here, else the one-line reason (e.g. no checkpoint)."""
    try:
        make_policy(model, exp.env(exp.horizons[0]), seed=0, checkpoint=exp.checkpoint(model))
    except Exception as exc:  # noqa: BLE001 - any failure to build the policy is reported
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"{type(exc).__name__}: {text}" if isinstance(exc, ImportError) else text
    return None


def plan_cells(exp: Experiment, skip: set[str] = frozenset()) -> list[Cell]:
    cells = [Cell(m, T) for T in exp.horizons for m in exp.policy_models if m not in skip]
    if exp.milp_variants:
        cells += [Cell(MILP, T) for T in exp.horizons]
    # long horizons and MILP/learned cells first: they take longest
    weight = lambda c: (c.horizon, c.model == MILP or takes_checkpoint(c.model))
    return sorted(cells, key=weight, reverse=True)


def run_study(exp: Experiment, out: Path, workers: int | None = None, fresh: bool = False,
              log: TextIO | None = sys.stderr, backend: str = "local",
              address: str | None = None) -> StudyRun:
    """Run (or load from the cache) every cell of `exp`; returns all records. `backend`
    "ray" runs the cells on the Ray cluster at `address` instead of local processes."""
    t0 = time.perf_counter()
    say: Callable[[str], None] = (lambda s: print(s, file=log, flush=True)) if log else \
        (lambda s: None)
    if exp.milp_variants and not solver_available(exp.milp.solver):
        raise MilpError(f"{exp.source}: milp.solver: {exp.milp.solver} is not available here")
    skipped = {}
    for m in exp.policy_models:
        if m not in BUILTIN:                  # random and greedy are always there
            why = available(exp, m)
            if why:
                skipped[m] = why
                say(f"evaluate: {m}: not available, left out ({why})")
    cells = plan_cells(exp, set(skipped))
    digests = {m: checkpoint_digest(exp, m) for m in exp.policy_models if m not in skipped}
    cache = out / "cells"
    cache.mkdir(parents=True, exist_ok=True)
    keys = {c: cell_key(exp, c, digests.get(c.model)) for c in cells}
    done: dict[Cell, list[dict]] = {}
    seconds: dict[str, float] = {}
    for c in cells:
        hit = None if fresh else _load(cache / f"{c.id}.json", keys[c])
        if hit is not None:
            done[c], seconds[c.id] = hit
    todo = [c for c in cells if c not in done]
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    where = (f"the Ray cluster at {address or 'the default address'}" if backend == "ray"
             else f"{n_workers} worker{'s' * (n_workers > 1)}")
    say(f"evaluate: {len(cells)} cells ({len(done)} cached, {len(todo)} to run on {where}); "
        f"results in {out}")
    progress = _Progress(len(todo), n_workers, say)

    def finish(c: Cell, recs: list[dict], secs: float) -> None:
        _save(cache / f"{c.id}.json", keys[c], recs, secs)
        done[c], seconds[c.id] = recs, secs
        progress.done(c, recs, secs)

    nodes: dict[str, int] = {}
    if todo and backend == "ray":
        n_workers, per_node = run_on_ray(exp, todo, address, finish)
        nodes = dict(sorted(per_node.items()))
        say(f"evaluate: cells per Ray node: {nodes}")
    elif todo and n_workers == 1:
        for c in todo:
            s0 = time.perf_counter()
            finish(c, run_cell(exp, c), time.perf_counter() - s0)
    elif todo:
        ctx = multiprocessing.get_context("spawn")
        pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx)
        try:
            futures = {pool.submit(_timed, exp, c): c for c in todo}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    recs, secs = f.result()
                    finish(futures[f], recs, secs)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
    records = [r for c in cells for r in done[c]]
    return StudyRun(records=records, skipped=skipped, cells_run=len(todo),
                    cells_cached=len(cells) - len(todo), wall_s=time.perf_counter() - t0,
                    workers=n_workers, cell_seconds=seconds, backend=backend, nodes=nodes)


def _timed(exp: Experiment, cell: Cell) -> tuple[list[dict], float]:
    s0 = time.perf_counter()
    recs = run_cell(exp, cell)
    return recs, time.perf_counter() - s0


def _load(path: Path, key: str) -> tuple[list[dict], float] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("key") != key:
        return None
    return data["records"], float(data.get("seconds", 0.0))


def _save(path: Path, key: str, records: list[dict], seconds: float) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"key": key, "seconds": seconds, "records": records}))
    tmp.replace(path)


class _Progress:
    """One line per finished cell: what it gave, how long it took, and what is left."""

    def __init__(self, total: int, workers: int, say: Callable[[str], None]):
        self.total, self.workers, self.say = total, workers, say
        self.n, self.t0 = 0, time.perf_counter()

    def done(self, cell: Cell, recs: list[dict], secs: float) -> None:
        self.n += 1
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.n * (self.total - self.n)
        by_model: dict[str, list[float]] = {}
        for r in recs:
            by_model.setdefault(r["model"], []).append(r["pollen"])
        what = "; ".join(f"{m} {np.mean(v):.1f} ± {np.std(v, ddof=1) if len(v) > 1 else 0:.1f}"
                         for m, v in by_model.items())
        self.say(f"  [{self.n}/{self.total}] {cell.id} in {secs:.1f} s: pollen {what}"
                 f"  (elapsed {_hms(elapsed)}, about {_hms(left)} left)")


def _hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
