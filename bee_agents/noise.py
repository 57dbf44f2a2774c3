"""Counter-based noise for acting with a stochastic policy, in numpy (no torch).

The noise of one bee's draw is a pure function of (seed, the bee's row, the step, the stage,
the action): bees never leave their row, so (row, step) names one bee at one step. A bee in
its own ROS 2 process therefore draws exactly what the batched evaluator draws for it, with
no generator state to keep in step between processes. bee_agents.sampling draws with it in
torch, bee_agents.onnx_policy in numpy.
"""

from __future__ import annotations

import numpy as np

GOAL_STAGE, WORKER_STAGE = 1, 2
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S11, _S27, _S30, _S31 = (np.uint64(n) for n in (11, 27, 30, 31))
_S8, _S40 = np.uint64(8), np.uint64(40)


def _mix(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser, elementwise on uint64 (wrapping arithmetic; the caller silences
    numpy's overflow warnings)."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def seed_key(seed: int) -> np.ndarray:
    with np.errstate(over="ignore"):
        return _mix(np.array([seed & 0xFFFFFFFFFFFFFFFF], np.uint64))


def counters(n: int) -> np.ndarray:
    """The per-action counters: (j + 1) * golden, j < n."""
    with np.errstate(over="ignore"):
        return np.arange(1, n + 1, dtype=np.uint64) * _GOLDEN


def stage_uniforms(key: np.ndarray, row: np.ndarray, step: np.ndarray, stages: tuple[int, ...],
                   counts: np.ndarray) -> np.ndarray:
    """(len(stages), A, n) float64 uniforms in (0, 1) of each stage for the bees on `row` (A,)
    at `step` (A,), from `seed_key(seed)` (n = len(counts))."""
    cell = (row.astype(np.uint64) << _S40) | (step.astype(np.uint64) << _S8)
    with np.errstate(over="ignore"):
        cells = np.concatenate([cell | np.uint64(st) for st in stages])
        z = _mix(_mix(key ^ cells)[:, None] ^ counts[None, :])
    u = ((z >> _S11).astype(np.float64) + 0.5) / float(1 << 53)
    return u.reshape(len(stages), row.shape[0], counts.shape[0])


def uniforms(seed: int, row: np.ndarray, step: np.ndarray, stage: int, n: int) -> np.ndarray:
    """(A, n) float64 uniforms in (0, 1) for the bees on `row` (A,) at `step` (A,)."""
    return stage_uniforms(seed_key(seed), row, step, (stage,), counters(n))[0]


def gumbel(u: np.ndarray) -> np.ndarray:
    """Gumbel noise: argmax(logits + gumbel(u)) is one draw of Softmax(logits)."""
    return -np.log(-np.log(u))
