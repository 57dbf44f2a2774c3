"""Sampling a stochastic policy's masked distributions in torch, with the counter-based noise of
bee_agents.noise: a bee in its own ROS 2 process draws exactly what the batched evaluator
draws for it."""

from __future__ import annotations

import numpy as np
import torch

from .noise import GOAL_STAGE, WORKER_STAGE, uniforms

__all__ = ["GOAL_STAGE", "WORKER_STAGE", "gumbel_max", "sample", "uniforms"]


def gumbel_max(logits: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """One draw per row of Softmax(logits), given uniforms `u` of its shape (Gumbel-max);
    -inf entries are never drawn."""
    return (logits - torch.log(-torch.log(u))).argmax(-1)


def sample(logits: torch.Tensor, seed: int, row: np.ndarray, step: np.ndarray,
           stage: int) -> torch.Tensor:
    """gumbel_max with the counter-based uniforms of (seed, row, step, stage)."""
    u = torch.from_numpy(uniforms(seed, row, step, stage, logits.shape[-1]))
    return gumbel_max(logits.double(), u)
