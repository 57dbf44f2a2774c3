"""Shared fixtures: tiny configs and hand-built scenarios for exact rule checks."""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.config import Config, load_config
from bee_sim.core import NO_FAILURE, Scenario


@pytest.fixture(scope="session")
def tiny_cfg() -> Config:
    return load_config("tiny")


@pytest.fixture(scope="session")
def default_cfg() -> Config:
    return load_config()


def hand_scenario(grid: int, horizon: int, bees, flowers, seed: int = 0) -> Scenario:
    """bees: [(row, col, fail_step or None)]; flowers: [dict(row, col, owner, pollen=10,
    priority=0.6, t_min=0, t_max=horizon-1, hard=False)]."""
    def col(key, default=None, dtype=np.int64):
        return np.array([f.get(key, default) for f in flowers], dtype=dtype)
    return Scenario(
        seed=seed, grid=grid, horizon=horizon,
        flower_row=col("row"), flower_col=col("col"),
        pollen=col("pollen", 10.0, np.float64), priority=col("priority", 0.6, np.float64),
        t_min=col("t_min", 0), t_max=np.array([f.get("t_max", horizon - 1) for f in flowers]),
        hard=col("hard", False, bool), owner=col("owner"),
        bee_row=np.array([b[0] for b in bees]), bee_col=np.array([b[1] for b in bees]),
        fail_step=np.array([NO_FAILURE if b[2] is None else b[2] for b in bees]),
    )


def cfg_with(cfg: Config, **dotted) -> Config:
    return cfg.replace(**dotted)
