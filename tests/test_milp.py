"""The MILP baseline against the world core: positions, options, plans replayed exactly,
capacity and energy, the oracle as an upper bound, the command line. Tiny scenarios only."""

from __future__ import annotations

import argparse
import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import hand_scenario

from bee_sim.cli import main as bee_sim_main
from bee_sim.config import load_config
from bee_sim.core import HARVEST, World, generate
from bee_sim.core.actions import GROOM_OFFLOAD, GROOM_RECHARGE
from bee_sim.episode import run_episode
from bee_sim.milp import (
    MilpError,
    SolveOptions,
    bee_columns,
    candidates,
    execute,
    solve,
    solve_variants,
    without_failures,
)
from bee_sim.milp import command as milp_command
from bee_sim.milp.solve import _CBC_BOUND, _CBC_RESULT
from bee_sim.policies import make_policy, policy_names, takes_checkpoint

# the module: the package's attribute `solve` is the function
milp_solve = importlib.import_module("bee_sim.milp.solve")
ROOT = Path(__file__).resolve().parents[1]
SOLVERS = ["cbc", "highs"]


@pytest.fixture(scope="module")
def tiny():
    return load_config("tiny")


@pytest.fixture(scope="module")
def tight():
    """Energy and capacity both bind within 40 steps: recharges and offloads are decisions."""
    return load_config("tiny", {"bee.energy_max": 60, "bee.capacity": 30})


# ---------------------------------------------------------------- what the MILP is built on

def test_bee_columns_are_the_worlds_positions(tiny):
    scenario = generate(tiny, 2)                       # two bees fail during the episode
    cols = bee_columns(scenario)
    world = World(tiny, [scenario])
    policy = make_policy("greedy", tiny)
    while world.t < world.horizon:
        alive = world.alive[0]
        assert np.array_equal(world.bee_col[0][alive], cols[alive, world.t])
        world.step(*policy.act(world.obs))
    assert (~world.alive[0]).sum() == 2


def test_options_are_exactly_what_the_world_allows(tiny):
    """Paper variant, failures off, nothing harvested: at every step each bee's options are
    the task slots the action mask opens whose harvest would give pollen now."""
    scenario = generate(tiny, 5)
    cand = candidates(tiny, scenario, "paper")
    world = World(tiny, [without_failures(scenario)])
    opts = {(b, t): set() for b in range(scenario.n_bees) for t in range(scenario.horizon)}
    for b, t, j in zip(cand.bee, cand.step, cand.flower, strict=True):
        opts[(b, t)].add(int(j))
    checked = 0
    while world.t < world.horizon:
        t, obs = world.t, world.obs
        for i in range(scenario.n_bees):
            open_slots = np.flatnonzero(obs.action_mask[0, i, HARVEST:])
            want = set()
            for k in open_slots:
                j = int(obs.task_ids[0, i, k])
                inside = scenario.t_min[j] <= t <= scenario.t_max[j]
                soft_share = (tiny.flowers.soft_early_yield if t < scenario.t_min[j]
                              else tiny.flowers.soft_late_yield)
                if inside or (not scenario.hard[j] and soft_share > 0):
                    want.add(j)
            assert opts[(i, t)] == want, (i, t)
            checked += len(want)
        world.step(np.zeros((1, scenario.n_bees), np.int64))
    assert checked == len(cand) > 0


def test_oracle_options_on_orphans_start_the_step_after_the_failure(tiny):
    scenario = generate(tiny, 3)    # an orphan in its window the step after its owner fails
    cand = candidates(tiny, scenario, "oracle")
    assert cand.adopt.any()
    owner_fail = scenario.fail_step[scenario.owner[cand.flower[cand.adopt]]]
    assert (owner_fail >= 0).all()
    assert (cand.step[cand.adopt] >= owner_fail + 1).all()
    assert (cand.step[cand.adopt] == owner_fail + 1).any()
    fail = scenario.fail_step[cand.bee]
    assert ((fail < 0) | (cand.step < fail)).all()     # a failed bee has no options


# ---------------------------------------------------------------- plans replayed exactly

@pytest.mark.parametrize("solver", SOLVERS)
def test_paper_plan_replays_to_exactly_the_milp_objective(tiny, solver):
    for seed in range(6):
        scenario = generate(tiny, seed)
        sol = solve(tiny, scenario, "paper", SolveOptions(solver=solver))
        ran = execute(tiny, scenario, sol.plan, failures=False)
        assert sol.optimal and sol.gap == 0 and sol.bound == sol.objective
        assert ran.score.pollen == sol.pollen == sol.objective
        assert ran.score.invalid_actions == 0 and ran.off_plan == 0
        assert ran.score.flowers == sol.plan.harvests


def test_pinned_optima_of_one_tiny_scenario(tiny):
    scenario = generate(tiny, 3)
    res = solve_variants(tiny, scenario)
    assert [res[v].pollen for v in ("paper", "oracle", "static")] == [146.5, 128.0, 79.5]
    assert all(r.matches for r in res.values())


def test_static_plays_the_earliest_optimal_plan_whatever_the_solver(tiny):
    """The paper optimum is rarely unique; the static value is that of the optimal plan
    that harvests earliest, so CBC and HiGHS agree on it."""
    for seed in range(5):
        scenario = generate(tiny, seed)
        got = [solve_variants(tiny, scenario, ("paper", "static"), SolveOptions(solver=s))
               for s in SOLVERS]
        assert got[0]["paper"].pollen == got[1]["paper"].pollen
        assert got[0]["static"].pollen == got[1]["static"].pollen, seed
    late = solve_variants(tiny, generate(tiny, 3), ("static",), SolveOptions(early=False))
    assert late["static"].pollen <= 89.5


@pytest.mark.parametrize("solver", SOLVERS)
def test_oracle_plan_adopts_its_orphans_and_replays_exactly(tiny, solver):
    adopted = 0
    for seed in range(6):
        scenario = generate(tiny, seed)
        sol = solve(tiny, scenario, "oracle", SolveOptions(solver=solver))
        ran = execute(tiny, scenario, sol.plan, failures=True)
        assert ran.score.pollen == sol.pollen
        assert ran.adopted_as_planned and ran.off_plan == 0
        assert ran.score.orphans_harvested == len(sol.plan.adopter)
        adopted += len(sol.plan.adopter)
    assert adopted >= 5


def test_capacity_keeps_partial_harvests_and_offloads_between_runs(tiny):
    """One bee passes a flower at every step; C_max 30, pollen 20: the best is
    h, offload, h h(10 of 20 fits), offload, h = 20 + 30 + 20 = 70."""
    cfg = tiny.replace(**{"bee.capacity": 30, "env.bees": 1, "env.flowers": 6})
    scenario = hand_scenario(6, 6, [(1, 0, None)],
                             [dict(row=1, col=c, owner=0, pollen=20.0, hard=True)
                              for c in range(6)])
    sol = solve(cfg, scenario, "paper")
    ran = execute(cfg, scenario, sol.plan, failures=False)
    assert sol.pollen == ran.score.pollen == 70.0
    assert ran.score.pollen_lost == 10.0


def test_energy_forces_recharges_the_plan_survives(tiny):
    """E_max 20: a harvest (10) then a recharge (5) is all a bee can afford before it must
    recharge again, so six steps give three harvests (60) and no energy failure."""
    cfg = tiny.replace(**{"bee.energy_max": 20, "bee.capacity": 1000, "env.bees": 1,
                          "env.flowers": 6})
    scenario = hand_scenario(6, 6, [(1, 0, None)],
                             [dict(row=1, col=c, owner=0, pollen=20.0) for c in range(6)])
    sol = solve(cfg, scenario, "paper")
    ran = execute(cfg, scenario, sol.plan, failures=False)
    assert sol.pollen == ran.score.pollen == 60.0
    assert ran.score.failures_energy == 0
    assert (sol.plan.kind == GROOM_RECHARGE).sum() >= 2


def test_plans_replay_exactly_when_energy_and_capacity_bind(tight):
    recharges = offloads = 0
    for seed in range(4):
        scenario = generate(tight, seed)
        for variant, failures in (("paper", False), ("oracle", True)):
            sol = solve(tight, scenario, variant)
            ran = execute(tight, scenario, sol.plan, failures=failures)
            assert ran.score.pollen == sol.pollen, (seed, variant)
            assert ran.score.invalid_actions == 0, (seed, variant)
            recharges += int((sol.plan.kind == GROOM_RECHARGE).sum())
            offloads += int((sol.plan.kind == GROOM_OFFLOAD).sum())
    assert recharges > 0 and offloads > 0, "energy and capacity must both bind here"


def test_adoptions_respect_the_task_slots(tiny):
    scenario = generate(tiny, 2)
    full = int(np.bincount(scenario.owner).max())
    cfg = tiny.replace(**{"env.max_tasks": full})
    free = generate(tiny, 2)
    loose = solve(tiny, free, "oracle")
    sol = solve(cfg, scenario, "oracle")
    ran = execute(cfg, scenario, sol.plan, failures=True)
    assert ran.score.pollen == sol.pollen and ran.score.claims_rejected == 0
    own = np.bincount(scenario.owner, minlength=scenario.n_bees)
    per_bee = np.bincount(list(sol.plan.adopter.values()) or [0], minlength=scenario.n_bees)
    assert (own + per_bee * (len(sol.plan.adopter) > 0) <= full).all()
    assert sol.pollen <= loose.pollen


# ---------------------------------------------------------------- the oracle bounds policies

def _policies(cfg):
    yield "greedy", make_policy("greedy", cfg)
    for s in range(3):
        yield f"random{s}", make_policy("random", cfg, seed=s)
    for name in policy_names():
        if takes_checkpoint(name):
            try:
                policy = make_policy(name, cfg)
            except Exception:  # noqa: BLE001 - no torch or no checkpoint here: nothing to check
                continue
            yield name, policy


def test_no_policy_ever_beats_the_oracle(tiny):
    for seed in range(8):
        scenario = generate(tiny, seed)
        res = solve_variants(tiny, scenario)
        oracle = res["oracle"].solution
        assert oracle.optimal
        assert res["static"].pollen <= oracle.bound
        assert res["static"].pollen <= res["paper"].pollen
        for name, policy in _policies(tiny):
            policy.reset(seed)
            got = run_episode(tiny, policy, scenario=scenario).score.pollen
            assert got <= oracle.bound + 1e-9, (seed, name, got, oracle.bound)


def test_learned_policies_never_beat_the_oracle():
    """The checkpoints act on the default 12x12 world; a short horizon keeps this quick."""
    cfg = load_config(None, {"env.horizon": 40})
    learned, reason = [], "none registered"
    for name in policy_names():
        if not takes_checkpoint(name):
            continue
        try:
            learned.append((name, make_policy(name, cfg)))
        except Exception as exc:  # noqa: BLE001 - no torch or no checkpoint here
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if not learned:
        pytest.skip(f"no learned policy available ({reason})")
    for seed in (1000000, 1000001, 1000002):
        scenario = generate(cfg, seed)
        bound = solve(cfg, scenario, "oracle").bound
        for name, policy in learned:
            policy.reset(seed)
            got = run_episode(cfg, policy, scenario=scenario).score.pollen
            assert got <= bound + 1e-9, (seed, name, got, bound)


def test_priority_weight_adds_lambda_rho_per_high_priority_flower(tiny):
    scenario = generate(tiny, 0)
    plain = solve(tiny, scenario, "paper")
    weighted = solve(tiny, scenario, "paper", SolveOptions(priority_weight=100.0))
    ran = execute(tiny, scenario, weighted.plan, failures=False)
    high = ran.score.priority_harvested[-1]                  # rho = 0.99
    assert high == 4
    assert weighted.objective == pytest.approx(weighted.pollen + 100.0 * 0.99 * high)
    assert ran.score.pollen == weighted.pollen <= plain.pollen


# ---------------------------------------------------------------- errors, parsing, layering

def test_bad_options_are_one_line_errors(tiny):
    scenario = generate(tiny, 0)
    for opts, needle in ((SolveOptions(solver="gurobi"), "unknown solver"),
                         (SolveOptions(time_limit=0), "time limit"),
                         (SolveOptions(gap=1.5), "gap")):
        with pytest.raises(MilpError, match=needle):
            solve(tiny, scenario, "paper", opts)
    with pytest.raises(ValueError, match="unknown MILP variant"):
        candidates(tiny, scenario, "greedy")


def test_cbc_log_gives_the_bound_of_a_stopped_solve():
    log = ("Result - Stopped on time limit\n\nObjective value:                8185.00000000\n"
           "Lower bound:                    -8201.089\nGap:                            0.00\n")
    assert _CBC_RESULT.search(log).group(1) == "Stopped on time limit"
    assert abs(float(_CBC_BOUND.search(log).group(1))) == 8201.089


def test_the_milp_imports_only_the_world_library():
    world = ("config", "core", "cliargs")
    for path in sorted((ROOT / "bee_sim" / "milp").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 2:
                assert (node.module or "").split(".")[0] in world, path.name
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                assert not node.module.startswith("bee_sim") or node.module.split(".")[1] in (
                    *world, "milp"), path.name


def test_the_milp_package_and_command_load_without_the_solver():
    """PuLP is imported by the first solve: `bee-sim episode` and the world library do not
    load it, and run where it is not installed."""
    code = ("import sys, bee_sim.milp, bee_sim.milp.command, bee_sim.cli; "
            "print(','.join(m for m in ('pulp', 'highspy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == ""


# ---------------------------------------------------------------- the command line

def test_bee_sim_milp_prints_each_variant(capsys):
    assert bee_sim_main(["milp", "--config", "tiny", "--seed", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {v: out["variants"][v]["pollen"] for v in out["variants"]} == {
        "paper": 146.5, "oracle": 128.0, "static": 79.5}
    assert out["variants"]["paper"]["matches"] and out["recorded"] is None


@pytest.mark.parametrize("args, needle", [
    (["milp", "--variants", "paper,best"], "unknown MILP variant 'best'"),
    (["milp", "/nonexistent/run.mcap"], "no such file"),
    (["milp", "--config", "tiny", "--time-limit", "-1"], "time limit"),
    (["milp", "--config", "nope"], "no such config file"),
    (["milp", "--config", "tiny", "--solver", "gurobi"], "unknown solver 'gurobi'"),
])
def test_bee_sim_milp_errors_are_one_line_exit_2(args, needle, capsys):
    assert bee_sim_main(args) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


def test_the_milp_command_reads_a_recording_through_the_reader_it_is_given(tiny, tmp_path,
                                                                        capsys):
    """The command sits below the ROS 2 layer: the caller hands it `load_run`."""
    run = tmp_path / "run.mcap"
    run.write_bytes(b"")
    asked = []

    def load_run(path):
        asked.append(path)
        return generate(tiny, 3), tiny, {"policy": "greedy", "complete": False, "steps": 20,
                                         "pollen": 73.0, "failures_lost": 1}

    parser = argparse.ArgumentParser(prog="bee-sim")
    milp_command.register(parser.add_subparsers(), load_run=load_run)
    args = parser.parse_args(["milp", str(run), "--variants", "paper,static"])
    assert args.func(args) == 0
    assert asked == [str(run)]
    out = capsys.readouterr().out
    assert (f"recorded run: policy greedy (interrupted after 20 steps); 1 agents lost, pollen "
            f"73.0 = {100 * 73 / 146.5:.1f}% of paper, {100 * 73 / 79.5:.1f}% of static") in out
    # without a reader a recording is one line, exit 2
    parser = argparse.ArgumentParser(prog="bee-sim")
    milp_command.register(parser.add_subparsers())
    args = parser.parse_args(["milp", str(run)])
    assert milp_command.main_with_errors("milp", args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs the ROS 2 layer" in err[0]


def _record(path: Path, cfg, seed: int) -> float:
    """A minimal recording: the scenario and the summary of an in-process greedy run."""
    # rclpy is optional (the callers skip without it): the ROS 2 layer is imported here
    from bee_sim.ros import topics
    from bee_sim.ros.convert import scenario_to_msg, summary_msg
    from bee_sim.ros.recording import Recorder
    scenario = generate(cfg, seed)
    score = run_episode(cfg, make_policy("greedy", cfg), scenario=scenario).score
    with Recorder(path, topics.all_topics(cfg.env.bees)) as rec:
        rec.write(topics.SCENARIO.name, scenario_to_msg(scenario, cfg, "greedy"), 1)
        rec.write(topics.SUMMARY.name, summary_msg(score, seed, "greedy", True, 0, 0), 2)
    return score.pollen


def test_milp_of_a_recording_prints_the_run_as_percent_of_each_variant(tiny, tmp_path,
                                                                      capsys):
    pytest.importorskip("rclpy")
    from bee_sim.ros.milp_main import main as milp_main
    path = tmp_path / "run"          # a bag directory
    pollen = _record(path, tiny, 3)
    assert milp_main([str(path), "--solver", "highs"]) == 0
    out = capsys.readouterr().out
    pct = [100 * pollen / v for v in (146.5, 128.0, 79.5)]
    assert (f"policy greedy, pollen {pollen:.1f} = {pct[0]:.1f}% of paper, {pct[1]:.1f}% of "
            f"oracle, {pct[2]:.1f}% of static") in out
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    assert milp_main([str(bad)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_a_solver_that_is_not_installed_is_a_one_line_error(monkeypatch, capsys):
    monkeypatch.setattr(milp_solve, "solver_available", lambda name: False)
    assert bee_sim_main(["milp", "--config", "tiny", "--solver", "highs"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "solver highs is not available here" in err[0]
