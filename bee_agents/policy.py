"""The learned policies as bee_sim policies: `make_ddqn` and `make_pg` are the factories that
`bee_sim.policies.make_policy("ddqn" | "pg", cfg, seed, checkpoint)` finds through the
`bee_sim.policies` entry points (setup.py). Each loads a checkpoint (checkpoint.py), rebuilds
its networks, and acts through LearnedPolicy (acting.py), traced and warmed.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from bee_retask.net import RetaskNet
from bee_retask.net import build as build_retask
from bee_sim.config import Config

from .acting import LearnedPolicy
from .algos import build_agent
from .checkpoint import check_compatible, mismatch, read_checkpoint
from .config import LearnerConfig, default_checkpoint

__all__ = ["load_checkpoint", "make_ddqn", "make_learned", "make_pg"]


def load_checkpoint(path: str | os.PathLike, algo: str | None = None
                    ) -> tuple[str, LearnerConfig, nn.Module, RetaskNet, dict[str, Any]]:
    """-> (algo, the config it was trained with, agent, retasking net, meta), both networks
    in eval mode; raises CheckpointError."""
    ck = read_checkpoint(path, algo)
    try:
        agent = build_agent(ck.algo, ck.cfg)
        agent.load_state_dict(ck.model)
        retask = build_retask(ck.cfg.retask_net)
        retask.load_state_dict(ck.retask)
    except (ValueError, RuntimeError, KeyError) as exc:
        raise mismatch(ck.path, exc) from None
    agent.eval()
    retask.eval()
    return ck.algo, ck.cfg, agent, retask, ck.meta


def make_learned(algo: str, cfg: Config, seed: int | None = 0,
                 checkpoint: str | os.PathLike | None = None) -> LearnedPolicy:
    """A trained `algo` policy acting in the world `cfg`, from `checkpoint` (default
    checkpoints/<algo>.pt): the checkpoint's learner settings (its retask_net pair features,
    pg.act) with the run's world."""
    path = Path(checkpoint) if checkpoint else default_checkpoint(algo)
    got, trained, agent, retask, _ = load_checkpoint(path, algo)
    check_compatible(path, trained.world, cfg)
    torch.set_num_threads(1)  # one agent's forward pass is small; threads only add latency
    policy = LearnedPolicy(dataclasses.replace(trained, world=cfg), got, agent, retask,
                           traced=True)
    policy.reset(seed)
    return policy


def make_ddqn(cfg: Config, seed: int | None = 0,
              checkpoint: str | os.PathLike | None = None) -> LearnedPolicy:
    """The `ddqn` entry point of bee_sim.policies."""
    return make_learned("ddqn", cfg, seed, checkpoint)


def make_pg(cfg: Config, seed: int | None = 0,
            checkpoint: str | os.PathLike | None = None) -> LearnedPolicy:
    """The `pg` entry point of bee_sim.policies."""
    return make_learned("pg", cfg, seed, checkpoint)

