"""The learned policies behind the shared `Policy` interface, and their checkpoints.

`LearnedPolicy.act(obs)` maps any (B, N) batch of local observations to actions and claim
scores, deterministically: the coordinator's and the worker's argmax over their masks (no
sampling at evaluation), and the retasking network's p_adopt as the claim score. Each bee's
row is computed from its own slice only, so one bee in its own ROS 2 process acts exactly as
it does in the batched evaluator.

A checkpoint is a `torch.save`d dict: format tag and version, the algorithm, the whole config
it was trained with (the network is rebuilt from that config), the policy weights, the
retasking network's weights and a `meta` record (episodes, seed, command). Loading a missing
or mismatched file raises a one-line `CheckpointError`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from bee_sim.config import Config, from_dict
from bee_sim.core.world import Observation

from .encoders import obs_tensors

FORMAT = "bee_agents.checkpoint"
VERSION = 1
ALGOS = ("ddqn", "pg")
CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, phrased as one line."""


def default_checkpoint(algo: str) -> Path:
    """checkpoints/<algo>.pt in the checkout (the symlink install shares it), else the
    installed share/bee_sim/checkpoints."""
    import os
    import sys
    candidates = [CHECKPOINT_DIR / f"{algo}.pt",
                  Path(sys.prefix) / "share" / "bee_sim" / "checkpoints" / f"{algo}.pt"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "bee_sim" / "checkpoints" / f"{algo}.pt")
    for c in candidates:
        if c.is_file():
            return c
    return candidates[0]


def build_agent(algo: str, cfg: Config) -> torch.nn.Module:
    if algo == "ddqn":
        from .ddqn import DDQNAgent
        return DDQNAgent(cfg)
    if algo == "pg":
        from .pg import PGAgent
        return PGAgent(cfg)
    raise CheckpointError(f"unknown algorithm {algo!r}: expected one of {', '.join(ALGOS)}")


def save_checkpoint(path: str | Path, algo: str, cfg: Config, agent: torch.nn.Module,
                    retask: torch.nn.Module, meta: dict) -> Path:
    dtype = getattr(torch, cfg.training.save_dtype)
    cast = lambda sd: {k: (v.to(dtype) if v.is_floating_point() else v)  # noqa: E731
                       for k, v in sd.items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save({"format": FORMAT, "version": VERSION, "algo": algo, "config": cfg.to_dict(),
                "model": cast(agent.state_dict()), "retask": cast(retask.state_dict()),
                "meta": meta}, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path, algo: str | None = None):
    """-> (algo, train_cfg, agent, retask, meta); raises CheckpointError."""
    from bee_retask.net import build as build_retask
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
    if ck.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: version {ck.get('version')}, this code "
                              f"reads version {VERSION}")
    if algo is not None and ck["algo"] != algo:
        raise CheckpointError(f"checkpoint {path}: holds a {ck['algo']} policy, not {algo}")
    try:
        tcfg = from_dict(ck["config"], f"{path}:config")
        agent = build_agent(ck["algo"], tcfg)
        agent.load_state_dict({k: v.float() if v.is_floating_point() else v
                               for k, v in ck["model"].items()})
        retask = build_retask(tcfg)
        retask.load_state_dict({k: v.float() for k, v in ck["retask"].items()})
    except (ValueError, RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"checkpoint {path}: does not match this code ({first})") from None
    agent.eval()
    retask.eval()
    return ck["algo"], tcfg, agent, retask, ck.get("meta", {})


def check_compatible(path, tcfg: Config, cfg: Config) -> None:
    """The world a checkpoint can act in: same grid and task-slot count it was trained on."""
    for key in ("grid", "max_tasks"):
        a, b = getattr(tcfg.env, key), getattr(cfg.env, key)
        if a != b:
            raise CheckpointError(f"checkpoint {path}: trained with env.{key}={a}, "
                                  f"this run has env.{key}={b}")


class LearnedPolicy:
    """A trained DDQN or PG agent with its retasking network, behind the Policy protocol."""

    def __init__(self, cfg: Config, algo: str, agent, retask, threads: int | None = None):
        self.cfg, self.name, self.agent, self.retask = cfg, algo, agent, retask
        if threads is not None:
            torch.set_num_threads(threads)

    def reset(self, seed: int | None = None) -> None:
        pass  # acting is deterministic (argmax); nothing to reseed

    @torch.inference_mode()
    def act(self, obs: Observation) -> tuple[np.ndarray, np.ndarray | None]:
        from bee_retask.net import claim_scores
        B, N = obs.bee.shape[:2]
        o = obs_tensors(obs)
        _, actions = self.agent.greedy(o)
        claims = claim_scores(self.retask, obs, self.cfg)
        return actions.numpy().reshape(B, N).astype(np.int64), claims


def make_learned(algo: str, cfg: Config, seed: int | None = 0,
                 checkpoint: str | None = None) -> LearnedPolicy:
    """The factory behind make_policy("ddqn" | "pg", cfg, seed, checkpoint=...)."""
    path = Path(checkpoint) if checkpoint else default_checkpoint(algo)
    got, tcfg, agent, retask, _ = load_checkpoint(path, algo)
    check_compatible(path, tcfg, cfg)
    tree = cfg.to_dict()
    tree["retask_net"] = tcfg.to_dict()["retask_net"]  # the pair features it was trained on
    cfg = from_dict(tree, cfg.source)
    torch.set_num_threads(1)  # one agent's forward pass is small; threads only add latency
    return LearnedPolicy(cfg, got, agent, retask)
