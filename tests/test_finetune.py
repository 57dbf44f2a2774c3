"""hdrl's RL stage (bee_agents/finetune.py): its advantages stop where a bee's episode does,
its warm-up trains only the critic, it then moves the policy, and a run interrupted in it
resumes to the weights of one that was not."""

from __future__ import annotations

import pytest
import torch

import bee_agents.finetune as ft
from bee_agents.checkpoint import read_checkpoint
from bee_agents.config import load_learner_config
from bee_agents.loop import Run
from bee_agents.pg import PGAgent
from bee_agents.train import run_training
from bee_retask.net import build as build_retask

TINY = ["hdrl.rounds=1", "hdrl.rollouts=1", "hdrl.embed_dim=16", "hdrl.heads=2",
        "retask_net.label_scenarios=2", "retask_net.epochs=2", "training.eval_scenarios=2"]


def tiny(*sets: str):
    return load_learner_config("tiny", [*TINY, *sets], learners="learners_tiny")


def test_gae_does_not_bootstrap_past_a_failure_or_the_horizon():
    """Two bees, three steps, gamma 0.5, lambda 1: bee 0 lives throughout, bee 1 fails in
    step 1 (it is not live at step 2). Worked by hand."""
    reward = torch.tensor([[1.0, 1.0], [0.0, 2.0], [4.0, 0.0]])
    value = torch.tensor([[1.0, 1.0], [2.0, 3.0], [1.0, 9.0]])
    live = torch.tensor([[True, True], [True, True], [True, False]])
    adv = ft.gae(reward, value, live, gamma=0.5, lam=1.0)
    # bee 0: returns 1 + 0.5 * 0 + 0.25 * 4 = 2, 0 + 0.5 * 4 = 2, 4 (the horizon: no V after)
    assert adv[:, 0].tolist() == [2.0 - 1.0, 2.0 - 2.0, 4.0 - 1.0]
    # bee 1: its return at step 1 is its reward alone (its value 9 at step 2 is not used)
    assert adv[:, 1].tolist() == [1.0 + 0.5 * 2.0 - 1.0, 2.0 - 3.0, 0.0]


def test_the_warmup_trains_only_the_critic_then_ppo_moves_the_policy(tmp_path):
    cfg = tiny("hdrl.finetune.updates=2", "hdrl.finetune.value_warmup=1",
               "hdrl.finetune.lr=0.001")
    torch.manual_seed(0)
    agent = PGAgent(cfg.hdrl, cfg.world.env.grid)
    retask = build_retask(cfg.retask_net).eval()
    before = {k: v.clone() for k, v in agent.state_dict().items()}
    run = Run(cfg, "hdrl", tmp_path, quiet=True)
    stages = ft.finetune(agent, retask, cfg, run, 0, None, lambda extra: None,
                         torch.device("cpu"))
    row = next(stages)
    after_warmup = {k: v.clone() for k, v in agent.state_dict().items()}
    moved = {k for k in before if not torch.equal(before[k], after_warmup[k])}
    assert moved and all(k.startswith("value_head.") for k in moved), sorted(moved)
    assert "pg_loss" not in row and row["v_loss"] > 0
    row = next(stages)
    moved = {k for k in before if not torch.equal(after_warmup[k], agent.state_dict()[k])}
    assert any(k.startswith("worker.") for k in moved) and any(
        k.startswith("goal_head.") for k in moved), sorted(moved)
    assert row["stage"] == "ppo" and "clip_frac" in row and row["samples"] > 0
    assert [r["round"] for r in run.rows] == [1, 2] and all("eval_pollen" in r for r in run.rows)


def test_a_run_interrupted_in_its_fine_tuning_resumes_to_the_same_weights(tmp_path,
                                                                           monkeypatch):
    """Ctrl-C in the second PPO iteration's update, then the same command again: it resumes
    after the first iteration, and its weights are those of a run that was never stopped."""
    cfg = tiny("hdrl.finetune.updates=2", "hdrl.finetune.value_warmup=0",
               "training.keep=last")
    whole = read_checkpoint(run_training("hdrl", cfg, out=tmp_path / "whole", quiet=True))
    calls = []
    real = ft.update

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ft, "update", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_training("hdrl", cfg, out=tmp_path / "cut", quiet=True)
    monkeypatch.setattr(ft, "update", real)
    resumed = read_checkpoint(run_training("hdrl", cfg, out=tmp_path / "cut", quiet=True))
    rows = Run(cfg, "hdrl", tmp_path / "cut").load_resume()["rows"]
    assert [r.get("stage", "imitation") for r in rows] == ["imitation", "ppo", "ppo"]
    assert resumed.meta["ppo"] == 2
    for k, v in whole.model.items():
        assert torch.equal(v, resumed.model[k]), k


def test_cuda_without_cuda_is_a_one_line_error_before_any_training(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this torch has CUDA")
    from bee_sim.cli import main
    code = main(["train", "--algo", "hdrl", "--config", "tiny", "--learners", "learners_tiny",
                 "--out", str(tmp_path), "--device", "cuda", "--quiet"])
    assert code == 2 and not (tmp_path / "retask.pt").exists()
