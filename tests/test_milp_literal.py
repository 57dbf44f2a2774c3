"""The paper's MILP as written (bee_sim/milp/literal.py): its options are the world's reach
and windows, each capacity reading gives its own known number on a hand-built case, the
solve is optimal by brute force on tiny scenarios, the readings are ordered, and the
variant reaches the command line and the study's tables. Tiny scenarios only."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from conftest import hand_scenario

from bee_sim.cli import main as bee_sim_main
from bee_sim.config import load_config
from bee_sim.core import HARVEST, generate
from bee_sim.milp import (
    CAPACITIES,
    TASK_SETS,
    LiteralOptions,
    MilpError,
    candidates,
    replay_literal,
    solve,
    solve_literal,
    solve_variants,
)
from bee_sim.milp.literal import counted_pollen, literal_options
from bee_sim.study.paper import beside_the_paper
from bee_sim.study.stats import Cells
from bee_sim.study.tables import Tables

pytestmark = pytest.mark.milp
READINGS = list(itertools.product(CAPACITIES, TASK_SETS))


@pytest.fixture(scope="module")
def tiny():
    return load_config("tiny")


@pytest.fixture(scope="module")
def small():
    """Worlds small enough to enumerate every plan (up to 40,000 of them); C_max 30 binds
    after two harvests, and the three bees' rows share flowers."""
    return load_config("tiny", {"env.grid": 4, "env.bees": 3, "env.flowers": 7,
                                "env.horizon": 10, "bee.capacity": 30,
                                "flowers.window_length": [0.2, 0.5]})


def _three_flowers(tiny):
    """One bee on row 1 passes three flowers of 20 in its row; C_max 30."""
    cfg = tiny.replace(**{"bee.capacity": 30, "env.bees": 1, "env.flowers": 3})
    scenario = hand_scenario(6, 6, [(1, 0, None)],
                             [dict(row=1, col=c, owner=0, pollen=20.0, hard=True)
                              for c in (1, 3, 5)])
    return cfg, scenario


# ---------------------------------------------------------------- what it is built on

def test_own_options_are_the_paper_variants_in_window_options(tiny):
    """Families 1 and 4 are the world's reach at the world's positions and the windows:
    with own task sets, exactly the paper variant's options inside the windows."""
    for seed in range(4):
        scenario = generate(tiny, seed)
        lit = literal_options(scenario, "own")
        cand = candidates(tiny, scenario, "paper")
        keep = cand.in_window
        assert (sorted(zip(lit.bee, lit.step, lit.flower, strict=True))
                == sorted(zip(cand.bee[keep], cand.step[keep], cand.flower[keep],
                              strict=True)))
        wide = literal_options(scenario, "any")
        assert set(zip(lit.bee, lit.step, lit.flower, strict=True)) <= set(
            zip(wide.bee, wide.step, wide.flower, strict=True))


def test_with_no_capacity_and_own_task_sets_it_is_the_paper_variant(tiny):
    """All-hard windows, energy that never binds, offloads free between runs: the world's
    `paper` optimum is exactly the five families on own task sets (the `none` reading)."""
    cfg = tiny.replace(**{"flowers.hard_fraction": 1.0})
    for seed in range(4):
        scenario = generate(cfg, seed)
        assert solve_literal(cfg, scenario, LiteralOptions("none", "own")).objective == \
            solve(cfg, scenario, "paper").pollen, seed


def test_counted_pollen_reads_capacity_four_ways():
    harvests = [(0, 20.0), (2, 20.0), (4, 20.0)]
    assert counted_pollen(harvests, 30, "none") == 60
    assert counted_pollen(harvests, 30, "total") is None
    assert counted_pollen(harvests[:1], 30, "total") == 20
    assert counted_pollen(harvests, 30, "overshoot") is None
    assert counted_pollen(harvests[:2], 30, "overshoot") == 40      # starts at 20 < 30
    assert counted_pollen(harvests, 30, "partial") == 30


# ---------------------------------------------------------------- the capacity readings

@pytest.mark.parametrize("capacity, expected", [
    ("none", 60.0), ("total", 20.0), ("overshoot", 40.0), ("partial", 30.0)])
def test_each_capacity_reading_gives_its_own_number(tiny, capacity, expected):
    """Three flowers of 20, C_max 30: none takes all (60); total one (20, the knapsack);
    overshoot two (the second starts at load 20 < 30: 40); partial stores 30."""
    cfg, scenario = _three_flowers(tiny)
    lit = solve_literal(cfg, scenario, LiteralOptions(capacity, "own"))
    assert lit.solution.optimal and lit.objective == expected
    # partial: a third harvest into the full load would store nothing, so it is not planned
    assert (lit.harvester >= 0).sum() == {"none": 3, "total": 1, "overshoot": 2,
                                          "partial": 2}[capacity]
    score, note = replay_literal(cfg, scenario, lit)
    # the world stores what fits and never offloads here: its replay is the partial number
    assert score.pollen == min(lit.gained.sum(), 30.0) and "no offloads" in note
    assert score.invalid_actions == 0 and score.failures == 0


def test_a_flower_one_bee_reaches_and_another_owns_needs_any_task_sets(tiny):
    """Bee 0 (row 1) owns a flower on row 3 that only bee 1 (row 3) reaches, and a flower on
    row 2 that both reach: `any` lets bee 1 take the first, and still counts the shared one
    once (family 3)."""
    cfg = tiny.replace(**{"env.bees": 2, "env.flowers": 2})
    scenario = hand_scenario(6, 6, [(1, 0, None), (3, 0, None)],
                             [dict(row=3, col=2, owner=0, pollen=15.0, hard=True),
                              dict(row=2, col=4, owner=0, pollen=12.0, hard=True)])
    own = solve_literal(cfg, scenario, LiteralOptions("none", "own"))
    wide = solve_literal(cfg, scenario, LiteralOptions("none", "any"))
    assert own.objective == 12.0 and wide.objective == 27.0
    assert wide.harvester[0] == 1
    replay, note = replay_literal(cfg, scenario, wide)
    assert replay.pollen == 27.0 and "moved" in note


def test_the_literal_solve_is_optimal_by_brute_force(small):
    """Every plan of tiny scenarios enumerated (each flower: not harvested, or at one of its
    options; one harvest per bee and step): the MILP's objective is the best of them under
    each capacity reading and task-set reading."""
    distinct = 0
    for seed in range(4):
        scenario = generate(small, seed)
        for tasks in TASK_SETS:
            opts = literal_options(scenario, tasks)
            best = _brute_force(opts, float(small.bee.capacity))
            for capacity in CAPACITIES:
                lit = solve_literal(small, scenario, LiteralOptions(capacity, tasks))
                assert lit.solution.optimal and lit.objective == best[capacity], (
                    seed, tasks, capacity)
            distinct += len(set(best.values())) == len(CAPACITIES)
    assert distinct >= 4          # cases where the four readings all differ


def _brute_force(opts, capacity: float, limit: int = 40000) -> dict[str, float]:
    flowers = sorted(set(opts.flower.tolist()))
    choices = [[None] + [(int(b), int(t)) for b, t, f in zip(opts.bee, opts.step, opts.flower,
                                                             strict=True) if f == j]
               for j in flowers]
    assert np.prod([len(c) for c in choices], dtype=float) <= limit
    pollen = {int(f): float(p) for f, p in zip(opts.flower, opts.pollen, strict=True)}
    best = dict.fromkeys(CAPACITIES, 0.0)
    for plan in itertools.product(*choices):
        taken = [(j, c) for j, c in zip(flowers, plan, strict=True) if c is not None]
        if len({c for _, c in taken}) < len(taken):
            continue                                        # two harvests in one bee-step
        per_bee: dict[int, list[tuple[int, float]]] = {}
        for j, (b, t) in taken:
            per_bee.setdefault(b, []).append((t, pollen[j]))
        for reading in CAPACITIES:
            got = [counted_pollen(h, capacity, reading) for h in per_bee.values()]
            if all(g is not None for g in got):
                best[reading] = max(best[reading], float(sum(got)))
    return best


def test_the_readings_are_ordered_and_any_never_below_own(tiny):
    """none >= overshoot >= partial >= total (each allows what the next one counts), and
    `any` task sets only add options."""
    cfg = tiny.replace(**{"bee.capacity": 40})
    for seed in range(3):
        scenario = generate(cfg, seed)
        got = {(c, t): solve_literal(cfg, scenario, LiteralOptions(c, t)).objective
               for c, t in READINGS}
        for t in TASK_SETS:
            assert got["none", t] >= got["overshoot", t] >= got["partial", t] \
                >= got["total", t], (seed, t)
        for c in CAPACITIES:
            assert got[c, "any"] >= got[c, "own"], (seed, c)


def test_partial_and_total_plans_replay_to_their_objective(tiny):
    """With no offload the world stores what the partial reading counts, so those plans (and
    the total ones, which never overflow) replay exactly, `any` ones in moved task sets."""
    cfg = tiny.replace(**{"bee.capacity": 40})
    for seed in range(3):
        scenario = generate(cfg, seed)
        for capacity, tasks in itertools.product(("total", "partial"), TASK_SETS):
            res = solve_variants(cfg, scenario, ("paper_literal",),
                                 literal=LiteralOptions(capacity, tasks))["paper_literal"]
            assert res.matches and res.replay.pollen == res.pollen, (seed, capacity, tasks)


# ---------------------------------------------------------------- variant, command, study

def test_the_variant_reports_the_literal_objective_as_its_pollen(tiny):
    scenario = generate(tiny, 3)
    res = solve_variants(tiny, scenario, ("paper", "paper_literal"))
    lit = res["paper_literal"]
    assert lit.pollen == lit.solution.objective == lit.score.pollen
    assert lit.literal == LiteralOptions() and lit.score.failures == 0
    assert lit.score.flowers == int((lit.solution.plan.kind == HARVEST).sum())
    d = lit.to_dict()
    assert d["capacity"] == LiteralOptions().capacity and "not a world score" in d["pollen_is"]
    with pytest.raises(MilpError, match="unknown capacity reading"):
        solve_literal(tiny, scenario, LiteralOptions("knapsack"))


def test_bee_sim_milp_solves_paper_literal(capsys):
    assert bee_sim_main(["milp", "--config", "tiny", "--seed", "3", "--variants",
                         "paper,paper_literal", "--literal-capacity", "overshoot",
                         "--literal-tasks", "own"]) == 0
    text = capsys.readouterr().out
    assert "paper_literal" in text and "capacity overshoot, own task sets" in text
    assert bee_sim_main(["milp", "--config", "tiny", "--seed", "3", "--variants",
                         "paper_literal", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["variants"]["paper_literal"]
    assert out["capacity"] == "partial" and out["tasks"] == "any" and out["matches"]
    assert bee_sim_main(["milp", "--config", "tiny", "--variants", "paper_literal",
                         "--literal-tasks", "all"]) == 2
    assert "unknown task-set reading 'all'" in capsys.readouterr().err


def _rec(model, T, pollen, scen=0):
    return {"model": model, "horizon": T, "scenario": scen, "run": 0, "pollen": pollen,
            "flowers": 1, "hd_percent": 50.0, "efficiency": pollen / 15.0,
            "pollen_available": 1500.0, "priorities": [0.3, 0.6, 0.99],
            "priority_harvested": [0, 0, 1], "priority_available": [2, 2, 2]}


def test_the_study_shows_the_literal_milp_beside_the_papers():
    recs = [_rec(m, 800, p + d, scen=k) for m, p in (("greedy", 1400.0), ("milp_paper", 1500.0),
                                                     ("milp_paper_literal", 1120.0))
            for k, d in enumerate((-10.0, 10.0))]
    table = beside_the_paper(Cells(recs), ["greedy", "milp_paper", "milp_paper_literal"])
    at = table.header.index("paper MILP")
    assert table.header[at + 1] == "ours MILP (paper, literal)"
    row = dict(zip(table.header, table.rows[0], strict=True))
    assert row["paper MILP"] == "1073.5" and row["ours MILP (paper, literal)"] == "1120.0 ± 14.1"
    assert row["ours Greedy % of MILP (paper, literal)"] == "125.0"
    assert any("MILP (paper, literal)" in n for n in table.notes)
    t7, _ = Tables(Cells(recs), ["greedy"], ["milp_paper", "milp_paper_literal"]).table7()
    assert "% of MILP (paper, literal): Greedy" in t7.header
    assert "pct_of_milp_paper_literal" in t7.csv_header


STUDY = """
name: tiny
out: {out}
env:
  config: tiny
  overrides:
    flowers.hard_fraction: 1.0
models: [greedy, milp_paper, milp_paper_literal]
horizons: [20]
scenarios: 2
runs: 1
seed: 1000000
milp: {{solver: cbc, time_limit: 20, gap: 0.0}}
figures: [pollen]
recordings: []
workers: 1
"""


def test_a_study_runs_the_literal_milp_and_reports_its_objective(tmp_path, tiny):
    out = tmp_path / "run"
    exp = tmp_path / "exp.yaml"
    exp.write_text(STUDY.format(out=out))
    assert bee_sim_main(["evaluate", "--config", str(exp), "--quiet"]) == 0
    solves = (out / "milp_solves.csv").read_text().splitlines()
    literal = [r.split(",") for r in solves if r.startswith("milp_paper_literal,")]
    assert len(literal) == 2 and all(r[3] == "optimal" for r in literal)
    cfg = tiny.replace(**{"flowers.hard_fraction": 1.0, "env.horizon": 20})
    expect = [solve_literal(cfg, generate(cfg, s)).objective for s in (1000000, 1000001)]
    assert [float(r[-1]) for r in literal] == expect       # pollen: the literal objective
    table = (out / "beside_the_paper.md").read_text()
    assert "| paper MILP | ours MILP (paper, literal) |" in table
