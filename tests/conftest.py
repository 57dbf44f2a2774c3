"""Shared fixtures (tiny configs, hand-built scenarios for exact rule checks) and the tiers.

The tiers, by marker (pyproject.toml lists them):
  ros    starts ROS 2 processes (the world, agents, replay over DDS, network namespaces)
  torch  needs torch (the learners, their checkpoints)
  milp   solves MILPs
  slow   a larger freshly seeded check, left out of the default run
`pytest -m "not ros"` is the fast tier; `scripts/dev.sh test` runs all but `slow`.
"""

from __future__ import annotations

import numpy as np
import pytest

from bee_sim.config import Config, load_config
from bee_sim.core import NO_FAILURE, Observation, Scenario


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


def one_bee(obs: Observation, b: int, i: int) -> Observation:
    """Bee i of scenario b's observation as an agent process has it: a (1, 1, ...) batch."""
    return type(obs)(**{k: (v[b:b + 1, i:i + 1] if k != "orphan_ids" else v[b:b + 1])
                        for k, v in vars(obs).items()})


def one_bee_slices(obs: Observation):
    """one_bee of every bee."""
    B, N = obs.bee.shape[:2]
    for b in range(B):
        for i in range(N):
            yield one_bee(obs, b, i)


# Which tests belong to which tier: a whole file, or one test of it.
TIERS: dict[str, tuple[str, ...]] = {
    "test_service.py": ("ros",),
    "test_service_trust.py": ("ros",),
    "test_netns.py": ("ros",),
    "test_recording.py::test_replay_publishes_every_step_record": ("ros",),
    "test_recording.py::test_replay_stops_quietly_on_ctrl_c": ("ros",),
    "test_recording.py::test_replay_at_rate_0_delivers_every_message": ("ros",),
    "test_recording.py::test_replay_names_the_messages_nobody_heard": ("ros",),
    "test_learners.py": ("torch",),
    "test_hdrl.py": ("torch",),
    "test_learners_fastpath.py": ("torch",),
    "test_encoders.py": ("torch",),
    "test_retask_net.py": ("torch",),
    "test_milp.py": ("milp",),
    "test_study.py": ("milp",),
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    asked_slow = "slow" in (config.getoption("-m") or "")
    skip_slow = pytest.mark.skip(reason="a slow check: run it with -m slow")
    for item in items:
        if "slow" in item.keywords and not asked_slow:
            item.add_marker(skip_slow)
        file = item.path.name
        test = f"{file}::{item.originalname}"
        for mark in TIERS.get(file, ()) + TIERS.get(test, ()):
            item.add_marker(getattr(pytest.mark, mark))
