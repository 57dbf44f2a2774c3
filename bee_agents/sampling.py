"""Counter-based sampling for acting with a stochastic policy.

The noise of one bee's draw is a pure function of (seed, the bee's row, the step, the stage,
the action): bees never leave their row, so (row, step) names one bee at one step. A bee in
its own ROS 2 process therefore draws exactly what the batched evaluator draws for it, with
no generator state to keep in step between processes.
"""

from __future__ import annotations

import numpy as np
import torch

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
GOAL_STAGE, WORKER_STAGE = 1, 2


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise on uint64 (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        z = z + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def uniforms(seed: int, row: np.ndarray, step: np.ndarray, stage: int, n: int) -> np.ndarray:
    """(A, n) float64 uniforms in (0, 1) for the bees on `row` (A,) at `step` (A,)."""
    base = _mix(np.array([seed & 0xFFFFFFFFFFFFFFFF], np.uint64))
    cell = ((row.astype(np.uint64) << np.uint64(40)) | (step.astype(np.uint64) << np.uint64(8))
            | np.uint64(stage))
    key = _mix(base ^ cell)[:, None]
    with np.errstate(over="ignore"):
        z = _mix(key ^ (np.arange(1, n + 1, dtype=np.uint64)[None, :] * _GOLDEN))
    return ((z >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)


def gumbel_max(logits: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """One draw per row of Softmax(logits), given uniforms `u` of its shape (Gumbel-max);
    -inf entries are never drawn."""
    return (logits - torch.log(-torch.log(u))).argmax(-1)


def sample(logits: torch.Tensor, seed: int, row: np.ndarray, step: np.ndarray,
           stage: int) -> torch.Tensor:
    """gumbel_max with the counter-based uniforms of (seed, row, step, stage)."""
    u = torch.from_numpy(uniforms(seed, row, step, stage, logits.shape[-1]))
    return gumbel_max(logits.double(), u)
