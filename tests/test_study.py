"""The evaluation study: the experiment file, cells, cache and resume, tables, p-values and
the figure, the run folder and publishing, on a tiny world (two horizons, two scenarios, two
runs)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pulp
import pytest
from PIL import Image
from scipy.stats import ranksums

from bee_sim.cli import main as bee_sim_main
from bee_sim.config import ConfigError, config_dir, load_config
from bee_sim.study.cells import Cell, cell_key, run_cell
from bee_sim.study.runner import run_study
from bee_sim.study.spec import load_experiment
from bee_sim.study.stats import Cells, ranksum_p
from bee_sim.study.tables import Tables

ROOT = Path(__file__).resolve().parents[1]

TINY = """
name: tiny
out: {out}
env:
  config: tiny
  overrides:
    flowers.hard_fraction: 1.0
models: [random, greedy, ddqn, milp_paper, milp_oracle, milp_static]
checkpoints: {{ddqn: /nonexistent/ddqn.pt}}
horizons: [20, 40]
scenarios: 2
runs: 2
seed: 1000000
milp: {{solver: cbc, time_limit: 20, gap: 0.0}}
figures: [pollen, hd_percent]
recordings: [/nonexistent/run.mcap]
workers: 1
"""


def write_exp(tmp_path: Path, text: str = TINY, **fmt) -> Path:
    path = tmp_path / "exp.yaml"
    path.write_text(text.format(out=run_folder(tmp_path), **fmt))
    return path


def run_folder(tmp_path: Path) -> Path:
    return tmp_path / "runs" / "study" / "tiny"


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


# ---------------------------------------------------------------- the experiment file

def test_the_shipped_experiment_is_the_papers_protocol():
    exp = load_experiment(ROOT / "config" / "experiment.yaml")
    assert exp.horizons == tuple(range(100, 1001, 100))
    assert (exp.scenarios, exp.runs) == (10, 3)
    assert exp.models == ("random", "greedy", "ddqn", "pg", "hdrl", "milp_paper",
                          "milp_oracle", "milp_static", "milp_paper_literal")
    assert exp.milp_variants == ("paper", "oracle", "static", "paper_literal")
    cfg = exp.env(300)
    assert cfg.flowers.hard_fraction == 1.0 and cfg.env.horizon == 300
    assert exp.figures == ("pollen",)
    assert exp.out == "runs/study/paper"      # a run folder (ignored by git), not results/


@pytest.mark.parametrize("change, needle", [
    ("models: [random, greedy, dqn]", "models[2]: unknown model 'dqn'"),
    ("horizons: [40, 20]", "horizons: expected increasing values"),
    ("scenarios: 0", "scenarios: expected a value >= 1"),
    ("figures: [pollen, fig9]", "figures[1]: expected one of"),
    ("colour: blue", "colour: unknown key"),
    ("seed: 0", "seed: scenario seeds 0..1 overlap the training seeds"),
    ("milp: {solver: gurobi, time_limit: 1, gap: 0}", "milp.solver: expected one of cbc"),
    ("checkpoints: {greedy: x.pt}", "checkpoints.greedy: only the learned models"),
])
def test_bad_experiment_files_are_one_line_errors(tmp_path, change, needle):
    key = change.split(":")[0]
    text = TINY.format(out=run_folder(tmp_path))
    lines = [ln for ln in text.splitlines() if not ln.startswith(key + ":")]
    path = tmp_path / "exp.yaml"
    path.write_text("\n".join(lines) + "\n" + change + "\n")
    with pytest.raises(ConfigError) as err:
        load_experiment(path)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_a_bad_env_override_names_the_experiment_file(tmp_path):
    path = write_exp(tmp_path, TINY.replace("flowers.hard_fraction: 1.0",
                                            "flowers.hard_fraction: 2.0"))
    with pytest.raises(ConfigError, match=r"exp.yaml: env: .*flowers.hard_fraction"):
        load_experiment(path)


def test_evaluate_exits_2_with_one_line_on_bad_input(tmp_path, capsys):
    assert bee_sim_main(["evaluate", "--config", str(tmp_path / "none.yaml")]) == 2
    assert bee_sim_main(["evaluate", "--config", str(write_exp(tmp_path)),
                         "--set", "models=[greedy, nobody]"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such" in err[0] and "unknown model 'nobody'" in err[1]


# ---------------------------------------------------------------- cells and the study

def test_a_policy_cell_reseeds_each_run_and_keeps_scenarios_fixed(tmp_path):
    exp = load_experiment(write_exp(tmp_path))
    recs = run_cell(exp, Cell("random", 40))
    assert [(r["scenario"], r["run"]) for r in recs] == [(1000000, 0), (1000001, 0),
                                                         (1000000, 1), (1000001, 1)]
    by_run = [[r["pollen"] for r in recs if r["run"] == k] for k in (0, 1)]
    assert by_run[0] != by_run[1]                                   # runs differ
    assert recs == run_cell(exp, Cell("random", 40))                # and repeat exactly
    greedy = run_cell(exp, Cell("greedy", 40))
    assert greedy[0]["pollen"] == greedy[2]["pollen"]               # deterministic policy


def test_a_recorded_bag_is_set_beside_the_milp(tmp_path):
    """A recording is a bag, a folder (`scripts/dev.sh demo` writes out/run): the study
    compares it. It once looked for a file, and skipped every bag as not found."""
    from recording_helpers import record_episode
    bag = tmp_path / "run"
    _, score = record_episode(bag, load_config("tiny", {"flowers.hard_fraction": 1.0}))
    path = write_exp(tmp_path, TINY.replace("[/nonexistent/run.mcap]", f"[{bag}]"))
    assert bee_sim_main(["evaluate", "--config", str(path), "--quiet", "--set",
                         "models=[greedy,milp_paper]", "--set", "horizons=[20]"]) == 0
    text = (run_folder(tmp_path) / "recordings.md").read_text()
    assert "not found" not in text, text
    assert f"| {bag} | greedy | 40 | {score.pollen:.1f} |" in text, text


def test_the_study_writes_tables_pvalues_figures_and_resumes(tmp_path, capsys):
    path = write_exp(tmp_path)
    out = run_folder(tmp_path)
    assert bee_sim_main(["evaluate", "--config", str(path), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "Table 6" in printed and "pollen Greedy" in printed
    for name in ("table6", "table7", "table8", "table6_pvalues", "table7_pvalues",
                 "table8_pvalues"):
        assert (out / f"{name}.md").is_file() and (out / f"{name}.csv").is_file()
    for png in ("figure3.png", "figure_hd_percent.png"):
        assert Image.open(out / png).size[0] > 400
    report = (out / "report.md").read_text()
    assert "DDQN not available, left out" in report and "/nonexistent/ddqn.pt" in report
    assert "not found (skipped)" in (out / "recordings.md").read_text()
    meta = json.loads((out / "study.json").read_text())
    assert meta["cells_run"] == 6 and meta["cells_cached"] == 0 and "ddqn" in meta["skipped"]

    rows = read_csv(out / "instances.csv")
    assert len(rows) == 2 * (2 * 2 * 2 + 3 * 2)   # T x (policies x scen x runs + milp x scen)
    oracle = {(r["horizon"], r["scenario"]): float(r["pollen"]) for r in rows
              if r["model"] == "milp_oracle"}
    for r in rows:
        if r["model"] in ("random", "greedy", "milp_static"):
            assert float(r["pollen"]) <= oracle[(r["horizon"], r["scenario"])]
    solves = read_csv(out / "milp_solves.csv")
    assert solves and all(s["status"] == "optimal" and s["matches"] == "True" for s in solves)

    pvals = read_csv(out / "table6_pvalues.csv")
    assert {(p["model_a"], p["model_b"]) for p in pvals} == {("random", "greedy")}
    assert all(0 <= float(p["p"]) <= 1 for p in pvals)

    # resume: nothing to run again, the same tables
    table6 = (out / "table6.md").read_text()
    assert bee_sim_main(["evaluate", "--config", str(path), "--quiet"]) == 0
    meta = json.loads((out / "study.json").read_text())
    assert meta["cells_run"] == 0 and meta["cells_cached"] == 6
    assert (out / "table6.md").read_text() == table6
    # a new horizon runs only its own cells
    assert bee_sim_main(["evaluate", "--config", str(path), "--quiet",
                         "--set", "horizons=[20, 30, 40]"]) == 0
    meta = json.loads((out / "study.json").read_text())
    assert (meta["cells_run"], meta["cells_cached"]) == (3, 6)


def test_cells_run_in_parallel_workers_give_the_same_records(tmp_path):
    exp = load_experiment(write_exp(tmp_path), ["horizons=[20]", "models=[random, milp_oracle]"])
    one = run_study(exp, tmp_path / "a", workers=1, log=None)
    two = run_study(exp, tmp_path / "b", workers=2, log=None)
    key = lambda r: (r["model"], r["scenario"], r["run"])
    strip = lambda rs: sorted(({k: v for k, v in r.items() if k != "solve_s"} for r in rs),
                              key=key)
    assert two.workers == 2 and strip(one.records) == strip(two.records)


# ---------------------------------------------------------------- statistics and tables

def _rec(model, T, pollen, flowers=1, hd=50.0, run=0, scen=0, avail=100.0):
    return {"model": model, "horizon": T, "scenario": scen, "run": run, "pollen": pollen,
            "flowers": flowers, "hd_percent": hd, "efficiency": 100 * pollen / avail,
            "pollen_available": avail, "priorities": [0.3, 0.6, 0.99],
            "priority_harvested": [1, 0, flowers - 1], "priority_available": [2, 2, 2]}


def test_tables_show_mean_std_bold_dagger_and_percent_of_milp():
    recs = [_rec("greedy", 100, p, scen=k) for k, p in enumerate([90.0, 110.0])] \
        + [_rec("random", 100, p, scen=k) for k, p in enumerate([40.0, 60.0])] \
        + [_rec("milp_paper", 100, p, scen=k) for k, p in enumerate([95.0, 95.0])]
    t = Tables(Cells(recs), ["random", "greedy"], ["milp_paper"])
    t6, p6 = t.table6()
    row = t6.rows[0]
    assert row[:4] == ["100", "50.0 ± 14.1", "**100.0 ± 14.1**†", "95.0 ± 0.0"]
    t7, _ = t.table7()
    assert t7.rows[0][4:6] == ["52.6", "**105.3 †**"]
    p = ranksum_p(np.array([40.0, 60.0]), np.array([90.0, 110.0]))
    assert p6.rows[0][:3] == ["100", "Random vs Greedy", f"{p:.3f}"]
    t8, _ = t.table8()
    assert t8.header[1] == "High (ρ=0.99) Random"
    # High, Medium, Low x (Random, Greedy, MILP); a tie between policies bolds both
    assert t8.rows[0][1:4] == ["**0.0** / 2.0", "**0.0** / 2.0", "0.0 / 2.0"]
    assert t8.rows[0][7:10] == ["**1.0** / 2.0", "**1.0** / 2.0", "1.0 / 2.0"]


def test_ranksum_p_is_scipys_two_sided_test():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([3.5, 5.0, 6.0, 7.0])
    assert ranksum_p(a, b) == pytest.approx(ranksums(a, b).pvalue)
    assert ranksum_p(np.ones(3), np.ones(3)) == 1.0


def test_a_solver_that_is_not_installed_stops_the_study_before_any_cell(tmp_path, monkeypatch,
                                                                      capsys):
    monkeypatch.setattr(pulp.PULP_CBC_CMD, "available", lambda self: False)
    assert bee_sim_main(["evaluate", "--config", str(write_exp(tmp_path)), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "milp.solver: cbc is not available here" in err[0]
    assert not list((run_folder(tmp_path) / "cells").glob("*.json"))


# ---------------------------------------------------------------- run folder and publishing

SMALL = ["models=[greedy, milp_paper]", "horizons=[20]", "scenarios=1", "runs=1",
         "figures=[pollen]", "recordings=[]"]


def test_results_are_published_to_results_only_on_request(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = str(write_exp(tmp_path))
    run = run_folder(tmp_path)
    argv = ["evaluate", "--config", path, "--quiet"] + [a for s in SMALL for a in ("--set", s)]
    assert bee_sim_main(argv) == 0
    assert (run / "table6.md").is_file() and list((run / "cells").glob("*.json"))
    assert not (tmp_path / "results").exists()          # nothing published without --publish

    assert bee_sim_main([*argv, "--publish"]) == 0      # default: results/<name>/
    assert "published" in capsys.readouterr().out
    published = tmp_path / "results" / "tiny"
    made = {f.name for f in run.iterdir() if f.is_file()}
    assert {f.name for f in published.iterdir()} == made     # every result, no cell cache
    assert {"table6.md", "instances.csv", "figure3.png", "report.md", "study.json"} <= made
    for name in made:
        assert (published / name).read_bytes() == (run / name).read_bytes()

    other = tmp_path / "elsewhere"
    assert bee_sim_main([*argv, "--publish", str(other)]) == 0
    assert {f.name for f in other.iterdir()} == made


def test_a_greedy_cells_key_follows_the_world_config_not_the_learners(tmp_path, monkeypatch):
    """The cache key holds what decides a cell: a learner setting (config/learners.yaml)
    decides no greedy or MILP cell, a world setting does."""
    exp_path = write_exp(tmp_path)
    keys = {}

    def key(tag, edit=None):
        cfgs = tmp_path / tag
        shutil.copytree(config_dir(), cfgs)
        if edit:
            name, old, new = edit
            text = (cfgs / name).read_text()
            assert old in text
            (cfgs / name).write_text(text.replace(old, new, 1))
        monkeypatch.setenv("BEE_SIM_CONFIG_DIR", str(cfgs))
        exp = load_experiment(exp_path)
        keys[tag] = {m: cell_key(exp, Cell(m, 20)) for m in ("greedy", "milp")}

    key("shipped")
    key("learner", ("learners.yaml", "lr_goal: 1.0e-3", "lr_goal: 5.0e-4"))
    key("world", ("default.yaml", "capacity: 100", "capacity: 90"))
    assert keys["learner"] == keys["shipped"]
    assert keys["world"]["greedy"] != keys["shipped"]["greedy"]
    assert keys["world"]["milp"] != keys["shipped"]["milp"]
