"""The checkpoint file of a trained policy.

A checkpoint is a `torch.save`d dict, loaded with `weights_only=True`:

    format    "bee_agents.checkpoint"
    version   2; files of version 1 (the first checkpoints) are read as well
    algo      ddqn or pg
    world     the world config it was trained in (bee_sim.config.Config.to_dict())
    learners  the learners' sections it was trained with: ddqn, pg, training, retask_net
              (version 1 kept both in one tree, `config`, with the study's `evaluation`)
    model     the policy weights, in training.save_dtype
    retask    the retasking network's weights
    meta      episodes, updates, validation pollen, seed, command

The networks are rebuilt from the config (bee_agents.policy.load_checkpoint). A missing,
foreign, wrong-algorithm, wrong-version or mismatched file is a one-line `CheckpointError`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from bee_sim.config import Config

from .config import LearnerConfig, from_record

FORMAT = "bee_agents.checkpoint"
VERSION = 2
READABLE = (1, 2)   # 1: the config as one tree under "config"; 2: "world" and "learners"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, phrased as one line."""


def mismatch(path: str | os.PathLike, exc: Exception) -> CheckpointError:
    """The one-line error of a checkpoint this code cannot rebuild (`exc`'s first line)."""
    text = str(exc).strip()
    first = text.splitlines()[0] if text else type(exc).__name__
    return CheckpointError(f"checkpoint {path}: does not match this code ({first})")


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A checkpoint as read: its config and its weights as float32 state dicts."""
    path: Path
    algo: str
    cfg: LearnerConfig
    model: dict[str, torch.Tensor]
    retask: dict[str, torch.Tensor]
    meta: dict[str, Any]


def save_checkpoint(path: str | os.PathLike, algo: str, cfg: LearnerConfig, agent: nn.Module,
                    retask: nn.Module, meta: dict[str, Any]) -> Path:
    dtype = getattr(torch, cfg.training.save_dtype)
    cast = lambda sd: {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in sd.items()}
    record = cfg.to_dict()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": FORMAT, "version": VERSION, "algo": algo, "world": record["world"],
                "learners": record["learners"], "model": cast(agent.state_dict()),
                "retask": cast(retask.state_dict()), "meta": meta}, tmp)
    tmp.replace(path)
    return path


def read_checkpoint(path: str | os.PathLike, algo: str | None = None) -> Checkpoint:
    """The checkpoint at `path` (holding an `algo` policy, if given); raises CheckpointError."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path}: not found (train one with "
                              f"`bee-sim train --algo {algo or 'ddqn'}`)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is one line
        raise CheckpointError(f"checkpoint {path}: unreadable ({type(exc).__name__})") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a bee_agents checkpoint")
    if ck.get("version") not in READABLE:
        raise CheckpointError(f"checkpoint {path}: version {ck.get('version')}, this code "
                              f"reads versions {', '.join(map(str, READABLE))}")
    if algo is not None and ck["algo"] != algo:
        raise CheckpointError(f"checkpoint {path}: holds a {ck['algo']} policy, not {algo}")
    try:
        record = (ck["config"] if ck["version"] == 1
                  else {"world": ck["world"], "learners": ck["learners"]})
        cfg = from_record(record, f"{path}:config")
        model = {k: v.float() if v.is_floating_point() else v for k, v in ck["model"].items()}
        retask = {k: v.float() for k, v in ck["retask"].items()}
    except (ValueError, KeyError, AttributeError) as exc:
        raise mismatch(path, exc) from None
    return Checkpoint(path, ck["algo"], cfg, model, retask, ck.get("meta", {}))


def check_compatible(path: str | os.PathLike, trained: Config, world: Config) -> None:
    """The world a checkpoint can act in: same grid, task-slot count and scale of the steps
    remaining as it was trained on."""
    for key in ("grid", "max_tasks", "steps_left_scale"):
        a, b = getattr(trained.env, key), getattr(world.env, key)
        if a != b:
            raise CheckpointError(f"checkpoint {path}: trained with env.{key}={a}, "
                                  f"this run has env.{key}={b}")
