"""What a harvest gives, by when it happens: the one definition of the time-window rule.

Times may be in steps or in fractions of T, as long as t, t_min and t_max share the unit;
each argument is a scalar or an array (they broadcast).
The world, the MILP's candidate harvests and the greedy policy all ask these two functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import FlowerConfig


def share(t: Any, t_min: Any, t_max: Any, hard: Any, flowers: FlowerConfig) -> np.ndarray:
    """The share of a flower's pollen (and of its harvest reward) that a harvest at t gives:
    1 inside [t_min, t_max]; outside it, 0 for a hard flower, and for a soft one
    `soft_early_yield` before the window (it has not bloomed) or `soft_late_yield` after it."""
    early = t < t_min
    return np.where(~early & (t <= t_max), 1.0, np.where(hard, 0.0, np.where(
        early, flowers.soft_early_yield, flowers.soft_late_yield)))


def not_to_pass_up(t: Any, t_min: Any, t_max: Any, hard: Any,
                   flowers: FlowerConfig) -> np.ndarray:
    """A harvest worth taking now, because waiting cannot give more: inside the window, or
    after it with a share left (the missed-harvest penalty; greedy's targets)."""
    inside = (t_min <= t) & (t <= t_max)
    return np.asarray(inside | ((t > t_max) & (share(t, t_min, t_max, hard, flowers) > 0)))


# The same two rules for one harvest, in scalar form: the compiled step (kernels.py) calls
# these; tests/test_rules.py checks them against the array forms above on every case.

def share_at(t: int, t_min: int, t_max: int, hard: bool, early_yield: float,
             late_yield: float) -> float:
    """`share` for one harvest, with the flowers' two yields given as numbers."""
    if t < t_min:
        return 0.0 if hard else early_yield
    if t <= t_max:
        return 1.0
    return 0.0 if hard else late_yield


def not_to_pass_up_at(t: int, t_min: int, t_max: int, hard: bool, late_yield: float) -> bool:
    """`not_to_pass_up` for one harvest."""
    return (t_min <= t <= t_max) or (t > t_max and not hard and late_yield > 0)
