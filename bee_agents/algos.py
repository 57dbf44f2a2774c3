"""The learned algorithms, in one place: a name, its agent network, its trainer.

`REGISTRY[name].agent(section, grid)` builds the network a config section describes (the
checkpoint loader rebuilds a saved policy so); `REGISTRY[name].train(cfg, run, retask)` is
what `bee-sim train --algo <name>` runs. Its names are bee_agents.config.ALGOS, the sections
of config/learners.yaml that hold each algorithm's settings (tests/test_learners.py checks
that the two agree).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from torch import nn

from bee_retask.net import RetaskNet

from . import ddqn, imitation, pg
from .config import AgentConfig, LearnerConfig
from .loop import Run


@dataclass(frozen=True)
class Algorithm:
    agent: Callable[[AgentConfig, int], nn.Module]                    # (section, env.grid)
    train: Callable[[LearnerConfig, Run, RetaskNet, bool], nn.Module]  # (cfg, run, retask, resume)


REGISTRY: dict[str, Algorithm] = {
    "ddqn": Algorithm(agent=ddqn.DDQNAgent, train=ddqn.train),
    "pg": Algorithm(agent=pg.PGAgent, train=pg.train),
    "hdrl": Algorithm(agent=pg.PGAgent, train=imitation.train),   # PG's network, imitation
}


def build_agent(algo: str, cfg: LearnerConfig) -> nn.Module:
    """A fresh `algo` network for `cfg`'s world, shaped by the `algo` section."""
    return REGISTRY[algo].agent(cfg.agent(algo), cfg.world.env.grid)
