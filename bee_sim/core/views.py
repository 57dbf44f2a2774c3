"""Flower features as a bee sees them, from the flowers' own data alone.

The world keeps its features in arrays it steps (world.py, kernels.py). An agent process has
only its own observation and the shared orphan list, so it builds the orphan list's features
itself, with these functions; `flower_static` is also what the world starts from, and
tests/test_views.py checks `orphan_view` against the world's own view, value for value.
"""

from __future__ import annotations

import numpy as np

from .features import FLOWER_FEATURES, FlowerFeature
from .reach import in_reach


def flower_static(flower_row: np.ndarray, flower_col: np.ndarray, t_min: np.ndarray,
                  t_max: np.ndarray, priority: np.ndarray, hard: np.ndarray, grid: int,
                  horizon: np.ndarray | int) -> np.ndarray:
    """The features of flowers that never change (position, window, priority, hardness), as
    float32 (..., F); the others are 0. Divided in float64, then rounded, as the world does."""
    g1 = max(grid - 1, 1)
    out = np.zeros((*np.shape(flower_row), len(FLOWER_FEATURES)), np.float32)
    out[..., FlowerFeature.X] = flower_col / g1
    out[..., FlowerFeature.Y] = flower_row / g1
    out[..., FlowerFeature.T_MIN] = t_min / horizon
    out[..., FlowerFeature.T_MAX] = t_max / horizon
    out[..., FlowerFeature.PRIORITY] = priority
    out[..., FlowerFeature.HARD] = hard
    return out


def urgency(t_max_frac: np.ndarray, now_frac: float | np.ndarray) -> np.ndarray:
    """u_j = 1 - max(0, t_max_j - t) / T (sec. 4.5), from the normalised t_max feature; in
    float32, elementwise as kernels._urgency."""
    return (1.0 - np.maximum(t_max_frac - np.float32(now_frac), 0.0)).astype(np.float32)


def orphan_view(flowers: np.ndarray, static: np.ndarray, flower_row: np.ndarray,
                flower_col: np.ndarray,
                bee_row: int, bee_col: int, t: int, horizon: int, grid: int,
                max_orphans: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One bee's view of the orphan list: the first `max_orphans` listed flowers (listed by
    flower id), with their urgency now and whether this bee reaches them.

    `flowers` are the listed flower ids in ascending order, `static` their `flower_static`
    (L, F), `flower_row` and `flower_col` their cells. Returns the observation's
    orphan_ids (O,) (-1 where empty), orphans (O, F) and orphan_mask (O,) (int8)."""
    n = min(len(static), max_orphans)
    ids = np.full(max_orphans, -1, np.int64)
    feats = np.zeros((max_orphans, len(FLOWER_FEATURES)), np.float32)
    mask = np.zeros(max_orphans, np.int8)
    if n:
        ids[:n] = flowers[:n]
        feats[:n] = static[:n]
        feats[:n, FlowerFeature.URGENCY] = urgency(static[:n, FlowerFeature.T_MAX], t / horizon)
        feats[:n, FlowerFeature.IN_REACH] = in_reach(np.asarray(bee_row), np.asarray(bee_col),
                                                     flower_row[:n], flower_col[:n], grid)
        mask[:n] = 1
    return ids, feats, mask
