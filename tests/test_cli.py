"""The `bee-sim` command as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys

from PIL import Image

from bee_sim.cli import main


def test_episode_prints_the_score(capsys):
    assert main(["episode", "--policy", "greedy", "--seed", "7", "--config", "tiny"]) == 0
    out = capsys.readouterr().out
    assert "pollen" in out and "HD%" in out and "failures" in out


def test_episode_json_matches_the_library(capsys, tiny_cfg):
    from bee_sim.episode import run_episode
    from bee_sim.policies import make_policy
    assert main(["episode", "--seed", "3", "--config", "tiny", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    expected = run_episode(tiny_cfg, make_policy("greedy", tiny_cfg, 3), seed=3).score
    assert printed["score"]["pollen"] == expected.pollen
    assert printed["score"]["flowers"] == expected.flowers


def test_episode_renders_a_gif(tmp_path, capsys):
    out = tmp_path / "ep.gif"
    assert main(["episode", "--config", "tiny", "--seed", "1", "--render", str(out)]) == 0
    with Image.open(out) as gif:
        assert gif.n_frames == 41  # reset + 40 steps


def test_set_overrides_reach_the_world(capsys):
    assert main(["episode", "--config", "tiny", "--set", "env.horizon=12", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["score"]["steps"] == 12


def test_scenario_saves_and_prints(tmp_path, capsys):
    from bee_sim.core import Scenario
    path = tmp_path / "s.json"
    assert main(["scenario", "--seed", "5", "--out", str(path)]) == 0
    assert Scenario.load(path).seed == 5
    assert main(["scenario", "--seed", "5"]) == 0
    assert "bee 0: row" in capsys.readouterr().out


def test_a_bad_value_is_one_line_and_status_2():
    proc = subprocess.run([sys.executable, "-m", "bee_sim.cli", "episode", "--set", "env.grid=-4"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "env.grid" in proc.stderr and "Traceback" not in proc.stderr


def test_an_unknown_policy_is_one_line():
    proc = subprocess.run([sys.executable, "-m", "bee_sim.cli", "episode", "--policy", "nope"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and "unknown policy 'nope'" in proc.stderr
