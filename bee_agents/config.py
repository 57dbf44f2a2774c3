"""The learners' configuration: config/learners.yaml beside the world's config.

A `LearnerConfig` is the world a learner trains in (bee_sim.config.Config: default.yaml or a
preset such as tiny.yaml) and the learners' own sections, read from config/learners.yaml:

    ddqn, pg,    one per learned algorithm (ALGOS); the keys they share (the encoder, the
    hdrl         worker, the return and the learning signal) are declared once, in AgentConfig
    training     how `bee-sim train` runs either (Table 5)
    retask_net   the retasking network (bee_retask.config)

`--set key=value` goes where its first key says: `--set env.grid=8` to the world,
`--set pg.embed_dim=16` to the learners. Every problem is a one-line ConfigError naming the
file (or `--set`) and the key. A checkpoint keeps the record of `to_dict()`; `from_record`
reads it, and the one-tree layout of the first checkpoints as well.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from bee_retask.config import RetaskNetConfig
from bee_sim.config import Config, config_dir, load_config, resolve_path, shipped_dirs
from bee_sim.config import from_record as world_from_record
from bee_sim.schema import (
    ConfigError,
    build,
    merge,
    override_pairs,
    read_tree,
    schema,
    set_dotted,
    show,
    spec,
    to_tree,
)

__all__ = ["ALGOS", "SEED_STRIDE", "AgentConfig", "ConfigError", "DDQNConfig", "FinetuneConfig",
           "HDRLConfig", "LearnerConfig", "PGConfig", "RetaskNetConfig", "TrainingConfig",
           "default_checkpoint", "from_record", "learners_file", "load_learner_config"]

# ---------------------------------------------------------------------------- schema


@schema
class AgentConfig:
    """What DDQN and PG share: their networks' shape, the return, the learning signal."""
    SECTION: ClassVar[str]

    # the learning signal
    gamma: float = spec(0.0, 1.0)
    reward_scale: float = spec(0.0, None, lo_open=True)
    grad_clip: float = spec(0.0, None, lo_open=True)
    # the networks: the encoder (sec. 4.3-4.5), the goal masks and the worker (sec. 4.2, 4.6)
    embed_dim: int = spec(8, 65536)
    heads: int = spec(1, 1024)
    pos_freqs: int = spec(1, 64)
    query_dim: int = spec(1, 65536)
    time_scale: float = spec(1.0, None, lo_open=True)
    harvest_range: float = spec(0.0, None)
    resource_goal_mask: bool = spec()
    groom_sets: str = spec(choices=("shared", "split"))   # eq. 14 as written, or one action each
    steps_left: bool = spec()   # the encoder also sees the steps remaining (not only t / T)
    bee_freqs: int = spec(0, 32)  # sin / cos of the load and energy shares at 2^k pi, k < this
    distance_shaping: bool = spec()

    def check(self, source: str) -> None:
        if self.embed_dim % self.heads:
            raise ConfigError(f"{source}: {self.SECTION}.heads: must divide "
                              f"{self.SECTION}.embed_dim={self.embed_dim}, got {self.heads}")


@schema
class DDQNConfig(AgentConfig):
    SECTION: ClassVar[str] = "ddqn"

    lr_worker: float = spec(0.0, 1.0, lo_open=True)
    lr_goal: float = spec(0.0, 1.0, lo_open=True)
    buffer: int = spec(1, 10**9)
    batch: int = spec(1, 10**6)
    epsilon_start: float = spec(0.0, 1.0)
    epsilon_end: float = spec(0.0, 1.0)
    epsilon_fraction: float = spec(0.0, 1.0, lo_open=True)
    target_update: int = spec(1, 10**9)
    learning_starts: int = spec(1, 10**9)
    update_every: int = spec(1, 10**6)

    def check(self, source: str) -> None:
        super().check(source)
        if self.epsilon_end > self.epsilon_start:
            raise ConfigError(f"{source}: ddqn.epsilon_end: expected <= ddqn.epsilon_start")


@schema
class PGConfig(AgentConfig):
    SECTION: ClassVar[str] = "pg"

    lr: float = spec(0.0, 1.0, lo_open=True)
    update_interval: int = spec(1, 10**9)
    value_coef: float = spec(0.0, None)
    entropy_coef: float = spec(0.0, None)
    normalize_advantage: bool = spec()
    retask_coef: float = spec(0.0, None)
    act: str = spec(choices=("sample", "mode"))


@schema
class FinetuneConfig:
    """hdrl's RL stage after imitation: PPO on the pollen each bee stores (bee_agents.finetune)."""
    updates: int = spec(0, 10**6)        # PPO iterations, one batched rollout each; 0: none
    horizons: tuple[int, ...] = spec(1, 1000000)   # T of an iteration's rollout, in turn
    lr: float = spec(0.0, 1.0, lo_open=True)        # the policy's (encoder, coordinator, worker)
    value_lr: float = spec(0.0, 1.0, lo_open=True)  # the critic's
    value_warmup: int = spec(0, 10**6)   # first iterations that fit only the critic
    epochs: int = spec(1, 1000)
    batch: int = spec(1, 10**6)
    clip: float = spec(0.0, 1.0, lo_open=True)      # PPO's ratio clip epsilon
    gae_lambda: float = spec(0.0, 1.0)
    entropy_coef: float = spec(0.0, None)


@schema
class HDRLConfig(AgentConfig):
    """The default learned policy: PG's network, trained by imitation of a teacher (behaviour
    cloning, then DAgger rounds on the learner's own states), acting by the modes; optionally
    fine-tuned by PPO on the pollen (`finetune`)."""
    SECTION: ClassVar[str] = "hdrl"

    lr: float = spec(0.0, 1.0, lo_open=True)
    teacher: str = spec(choices=("greedy", "rollout"))
    lookahead: int = spec(1, 100000)     # the rollout teacher's steps per tried action
    rounds: int = spec(1, 1000)          # round 0 follows the teacher; later ones the learner
    epochs: int = spec(1, 1000)          # passes over the aggregated data after each round
    batch: int = spec(1, 10**6)
    rollouts: int = spec(1, 10**6)       # batched rollouts (training.envs scenarios) a round
    beta: float = spec(0.0, 1.0)         # after round 0: share of bee-steps the teacher acts
    horizons: tuple[int, ...] = spec(1, 1000000)   # T of a round's rollouts, in turn
    finetune: FinetuneConfig


# training episode e of `training.seed` s plays the scenario of seed s * SEED_STRIDE + e
SEED_STRIDE = 1_000_003


@schema
class TrainingConfig:
    episodes: int = spec(1, 10**9)
    seed: int = spec(0, 2**63 - 1)
    envs: int = spec(1, 100000)
    horizons: tuple[int, ...] = spec(1, 1000000)
    eval_every: int = spec(1, 10**9)
    eval_scenarios: int = spec(1, 100000)
    eval_seed: int = spec(0, 2**63 - 1)
    threads: int = spec(1, 1024)
    save_dtype: str = spec(choices=("float32", "float16"))
    keep: str = spec(choices=("best", "last"))
    device: str = spec(choices=("cpu", "cuda"))   # where hdrl's updates run (its rollouts: CPU)

    def episode_seeds(self, first: int, n: int) -> list[int]:
        """The scenario seeds of training episodes first .. first + n - 1."""
        return [self.seed * SEED_STRIDE + first + i for i in range(n)]

    def validation_seeds(self) -> list[int]:
        """The scenario seeds of the evaluations during training (held out from training)."""
        return list(range(self.eval_seed, self.eval_seed + self.eval_scenarios))


# The learned algorithms, by name: each has its section here, and its network and trainer in
# bee_agents.algos.REGISTRY.
ALGO_SECTIONS: dict[str, type[AgentConfig]] = {"ddqn": DDQNConfig, "pg": PGConfig,
                                               "hdrl": HDRLConfig}
ALGOS: tuple[str, ...] = tuple(ALGO_SECTIONS)
SECTIONS: dict[str, type] = {**ALGO_SECTIONS, "training": TrainingConfig,
                             "retask_net": RetaskNetConfig}
WORLD_SECTIONS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Config)
                                        if f.name != "source")


@dataclass(frozen=True)
class LearnerConfig:
    world: Config
    ddqn: DDQNConfig
    pg: PGConfig
    hdrl: HDRLConfig
    training: TrainingConfig
    retask_net: RetaskNetConfig
    source: str = field(default="<dict>", compare=False)   # the learners' file

    def agent(self, algo: str) -> AgentConfig:
        """The section of learned algorithm `algo` (ddqn or pg)."""
        if algo not in ALGO_SECTIONS:
            raise ValueError(f"unknown algorithm {algo!r}: expected one of {', '.join(ALGOS)}")
        return getattr(self, algo)

    def learners_tree(self) -> dict[str, Any]:
        """The learners' sections as the plain tree of learners.yaml."""
        return {name: to_tree(getattr(self, name)) for name in SECTIONS}

    def to_dict(self) -> dict[str, Any]:
        """The record a checkpoint keeps: {"world": ..., "learners": ...}; see from_record."""
        return {"world": self.world.to_dict(), "learners": self.learners_tree()}

    def replace(self, **overrides: Any) -> LearnerConfig:
        """A copy with dotted-key overrides of either part, e.g.
        `cfg.replace(**{"env.horizon": 400, "training.episodes": 20})`."""
        world_sets, learner_sets = route(overrides)
        world = self.world.replace(**dict(world_sets)) if world_sets else self.world
        tree = self.learners_tree()
        for key, value in learner_sets:
            set_dotted(tree, key, value, self.source)
        return build_learners(world, tree, self.source)


# ---------------------------------------------------------------------------- building

def build_learners(world: Config, tree: Mapping[str, Any], source: str) -> LearnerConfig:
    """The learners' sections of `tree` (each validated) with `world`."""
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{source}: <top>: expected a mapping, got {show(tree)}")
    for key in tree:
        if key not in SECTIONS:
            hint = f"; {key} is a section of the world's file" if key in WORLD_SECTIONS else ""
            raise ConfigError(f"{source}: {key}: unknown section (known here: "
                              f"{', '.join(SECTIONS)}{hint})")
    parts = {}
    for name, cls in SECTIONS.items():
        if name not in tree:
            raise ConfigError(f"{source}: {name}: missing")
        parts[name] = build(cls, tree[name], source, prefix=f"{name}.")
    return LearnerConfig(world=world, source=source, **parts)


def route(overrides: Iterable[str] | Mapping[str, Any]
          ) -> tuple[list[tuple[str, Any]], list[tuple[str, Any]]]:
    """Split `--set` overrides by their first key: (the world's, the learners')."""
    world, learners = [], []
    for key, value in override_pairs(overrides):
        first = key.split(".")[0]
        if first in WORLD_SECTIONS:
            world.append((key, value))
        elif first in SECTIONS:
            learners.append((key, value))
        else:
            raise ConfigError(f"--set: {first}: unknown section (the world's: "
                              f"{', '.join(WORLD_SECTIONS)}; the learners': "
                              f"{', '.join(SECTIONS)})")
    return world, learners


# ---------------------------------------------------------------------------- files

def learners_file(name: str | os.PathLike | None = None) -> Path:
    """The learners' file: config/learners.yaml, or a path or preset name (learners_tiny)."""
    return config_dir() / "learners.yaml" if name is None else resolve_path(name)


def default_checkpoint(algo: str) -> Path:
    """The shipped checkpoint of `algo`: checkpoints/<algo>.pt in the checkout, else in the
    installed share/bee_sim/checkpoints (the first path when none exists)."""
    candidates = [d / f"{algo}.pt" for d in shipped_dirs("checkpoints")]
    return next((c for c in candidates if c.is_file()), candidates[0])


# ---------------------------------------------------------------------------- loading

def load_learner_config(world: str | os.PathLike | None = None,
                        overrides: Iterable[str] | Mapping[str, Any] = (),
                        learners: str | os.PathLike | None = None) -> LearnerConfig:
    """The world file (default.yaml or a preset) and the learners' file (learners.yaml), with
    `--set` overrides routed to either by their first key, validated."""
    world_sets, learner_sets = route(overrides)
    world_cfg = load_config(world, dict(world_sets))
    file = learners_file(learners)
    tree = read_tree(file)
    cfg = build_learners(world_cfg, tree, str(file))   # errors in the file name the file
    if not learner_sets:
        return cfg
    for key, value in learner_sets:
        set_dotted(tree, key, value, "--set")
    return dataclasses.replace(build_learners(world_cfg, tree, "--set"), source=str(file))


def from_record(tree: Mapping[str, Any], source: str = "<record>") -> LearnerConfig:
    """A config a checkpoint stored, perhaps with an older version: the layout of `to_dict`
    ({"world", "learners"}), or the single tree of the first checkpoints (the world's sections
    beside ddqn, pg, training, retask_net and the study's evaluation, which is dropped). A key
    added since takes its value from the default files (a checkpoint holds every key that
    shapes its networks); an unknown key or a bad value is still a one-line error."""
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{source}: <top>: expected a mapping, got {show(tree)}")
    if "world" in tree:
        for key in tree:
            if key not in ("world", "learners"):
                raise ConfigError(f"{source}: {key}: unknown key (known here: world, learners)")
        world_part, learner_part = tree["world"], tree.get("learners", {})
        if not isinstance(learner_part, Mapping):
            raise ConfigError(f"{source}: learners: expected a mapping, got {show(learner_part)}")
    else:
        world_part = tree
        learner_part = {k: v for k, v in tree.items() if k in SECTIONS}
    world = world_from_record(world_part, source)
    return build_learners(world, merge(read_tree(learners_file()), learner_part), source)
