"""Which flowers a bee can harvest: the one definition of reach (rules 4, 5 and 7).

A bee reaches the flowers at Manhattan distance <= 1: its own cell, the cells above and below
(rows do not wrap), and the cells just ahead and just behind in its row (columns wrap).
Every other module that needs reach calls these functions; none re-derives the rule.
"""

from __future__ import annotations

import numpy as np


def column_gap(col_a: np.ndarray, col_b: np.ndarray, grid: int) -> np.ndarray:
    """Distance between columns on the wrapped row."""
    gap = np.abs(col_a - col_b)
    return np.minimum(gap, grid - gap)


def in_reach(bee_row: np.ndarray, bee_col: np.ndarray, flower_row: np.ndarray,
             flower_col: np.ndarray, grid: int) -> np.ndarray:
    """True where the bee at (bee_row, bee_col) may harvest the flower; broadcasts."""
    return np.abs(bee_row - flower_row) + column_gap(bee_col, flower_col, grid) <= 1


def row_reaches(bee_row: np.ndarray, flower_row: np.ndarray) -> np.ndarray:
    """True where a bee riding `bee_row` has the flower in reach at some point of each lap.

    A bee visits every column of its row once per lap, so over a lap `in_reach` holds at the
    column of the flower exactly when the rows differ by at most one.
    """
    return np.abs(bee_row - flower_row) <= 1


def steps_until_reach(bee_row: np.ndarray, bee_col: np.ndarray, flower_row: np.ndarray,
                      flower_col: np.ndarray, grid: int) -> np.ndarray:
    """Steps of forward travel until the flower is in reach (0 if it is now), or -1 if never.

    `in_reach` solved for the offset, in O(1) per pair rather than one test per column (the
    greedy claim scores and the retask features ask it for every bee-orphan pair, each step):
    with d the forward column distance, a flower in the bee's row is in reach now if d is
    0, 1 or g - 1 and otherwise one column early, at d - 1; a flower in the next row only
    straight across, at d; any other row never. `tests/test_rules.py` checks it against
    stepping `in_reach` column by column.
    """
    rows = np.abs(np.asarray(bee_row) - np.asarray(flower_row))
    d = (np.asarray(flower_col) - np.asarray(bee_col)) % grid
    same_row = np.where((d <= 1) | (d == grid - 1), 0, d - 1)
    return np.where(rows == 0, same_row, np.where(rows == 1, d, -1)).astype(np.int64)


def in_reach_at(bee_row: int, bee_col: int, flower_row: int, flower_col: int,
                grid: int) -> bool:
    """`in_reach` for one bee and one flower, in scalar form for the compiled step
    (kernels.py); tests/test_rules.py checks it against `in_reach` on every cell."""
    gap = abs(bee_col - flower_col)
    return abs(bee_row - flower_row) + min(gap, grid - gap) <= 1


def column_gap_at(col_a: int, col_b: int, grid: int) -> int:
    """`column_gap` for two columns, in scalar form."""
    gap = abs(col_a - col_b)
    return min(gap, grid - gap)


def row_reaches_at(bee_row: int, flower_row: int) -> bool:
    """`row_reaches` for one bee and one flower, in scalar form."""
    return abs(bee_row - flower_row) <= 1


def steps_until_reach_at(bee_row: int, bee_col: int, flower_row: int, flower_col: int,
                         grid: int) -> int:
    """`steps_until_reach` for one bee and one flower, in scalar form: these three serve the
    policies that act for one bee (bee_sim.policies, bee_retask.features);
    tests/test_kernels.py checks each against its array form on every cell."""
    rows = abs(bee_row - flower_row)
    d = (flower_col - bee_col) % grid
    if rows == 0:
        return 0 if d <= 1 or d == grid - 1 else d - 1
    return d if rows == 1 else -1
