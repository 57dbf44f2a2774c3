"""The experiment file of `bee-sim evaluate` (config/experiment.yaml): schema and loader.

One YAML file selects the models, the environment (a world config file or preset plus
dotted-key overrides), the horizon sweep, scenarios and runs per cell, the MILP solver, the
figures, the recordings to compare and the run folder. It is read with the project's schema
machinery (bee_sim.schema: `extends:`, typed fields, ranges), so every problem is a one-line
`ConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bee_agents.config import load_learner_config

from ..config import Config, load_config
from ..milp import SOLVERS
from ..policies import policy_names, takes_checkpoint
from ..schema import ConfigError, build, parse_override, read_tree, schema, set_dotted, show, spec

MILP_MODELS = ("milp_paper", "milp_oracle", "milp_static", "milp_paper_literal")
FIGURES = ("pollen", "efficiency", "hd_percent", "flowers")


@schema
class EnvSpec:
    config: str = spec()               # config file or preset (e.g. default, all_hard)


@schema
class MilpSpec:
    solver: str = spec(choices=SOLVERS)
    time_limit: float = spec(0.0, None, lo_open=True)   # seconds per solve
    gap: float = spec(0.0, 1.0)                         # relative gap to stop at (0: optimal)


@schema
class _Fields:
    name: str = spec()
    env: EnvSpec
    models: tuple[str, ...] = spec()
    horizons: tuple[int, ...] = spec(1, 1000000)
    scenarios: int = spec(1, 100000)
    runs: int = spec(1, 10000)
    seed: int = spec(0, 2**62)
    milp: MilpSpec
    workers: int = spec(0, 4096)
    out: str = spec()                   # the run folder: results and the cell cache

    def check(self, source: str) -> None:
        known = known_models()
        for i, m in enumerate(self.models):
            if m not in known:
                raise ConfigError(f"{source}: models[{i}]: unknown model {m!r} (known: "
                                  f"{', '.join(known)})")
        if len(set(self.models)) != len(self.models):
            raise ConfigError(f"{source}: models: a model is listed twice")
        if list(self.horizons) != sorted(set(self.horizons)):
            raise ConfigError(f"{source}: horizons: expected increasing values without "
                              f"repeats")


@dataclass(frozen=True)
class Experiment:
    name: str
    env_config: str
    overrides: tuple[tuple[str, Any], ...]    # dotted key, value
    models: tuple[str, ...]
    horizons: tuple[int, ...]
    scenarios: int
    runs: int
    seed: int                                 # held-out scenario seeds: seed, seed+1, ...
    milp: MilpSpec
    figures: tuple[str, ...]
    checkpoints: tuple[tuple[str, str], ...]  # learned model -> weights file
    recordings: tuple[str, ...]
    workers: int                              # 0: every core
    out: str                                  # the run folder (e.g. runs/study/<name>)
    source: str

    @property
    def policy_models(self) -> tuple[str, ...]:
        return tuple(m for m in self.models if not m.startswith("milp_"))

    @property
    def milp_variants(self) -> tuple[str, ...]:
        return tuple(m[len("milp_"):] for m in self.models if m.startswith("milp_"))

    def env(self, horizon: int | None = None) -> Config:
        """The world config of the study (at `horizon`, if given)."""
        pairs = list(self.overrides)
        if horizon is not None:
            pairs.append(("env.horizon", horizon))
        return load_config(self.env_config, dict(pairs))

    def checkpoint(self, model: str) -> str | None:
        return dict(self.checkpoints).get(model)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["overrides"] = dict(self.overrides)
        out["checkpoints"] = dict(self.checkpoints)
        return out


def known_models() -> tuple[str, ...]:
    """The models an experiment may name: every policy make_policy knows, and the MILPs."""
    return (*policy_names(), *MILP_MODELS)


def learned_models() -> tuple[str, ...]:
    """The models that take a checkpoint (the learned ones, registered by bee_agents)."""
    return tuple(m for m in policy_names() if takes_checkpoint(m))


def load_experiment(path: str | os.PathLike, overrides: Iterable[str] = ()) -> Experiment:
    """Read, override (`key=value`, as `--set`) and validate an experiment file."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"{path}: no such experiment file")
    tree = read_tree(file)
    src = str(file)
    for text in overrides:
        key, value = parse_override(text)
        set_dotted(tree, key, value, "--set")
        src = f"{file} (with --set)"
    return from_tree(tree, src)


def from_tree(tree: Mapping[str, Any], src: str) -> Experiment:
    tree = dict(tree)
    env = dict(tree.get("env") or {}) if isinstance(tree.get("env"), Mapping) else tree.get("env")
    env_overrides = {}
    if isinstance(env, dict):
        env_overrides = env.pop("overrides", None) or {}
        tree["env"] = env
    if not isinstance(env_overrides, Mapping):
        raise ConfigError(f"{src}: env.overrides: expected a mapping of dotted keys, "
                          f"got {show(env_overrides)}")
    figures = _names(tree.pop("figures", []), "figures", src, FIGURES)
    checkpoints = tree.pop("checkpoints", None) or {}
    if not isinstance(checkpoints, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in checkpoints.items()):
        raise ConfigError(f"{src}: checkpoints: expected a mapping of model: file")
    recordings = tree.pop("recordings", None) or []
    if not isinstance(recordings, list) or not all(isinstance(r, str) for r in recordings):
        raise ConfigError(f"{src}: recordings: expected a list of recording paths (bags)")
    f = build(_Fields, tree, src)
    learned = learned_models()
    for name in checkpoints:
        if name not in learned:
            raise ConfigError(f"{src}: checkpoints.{name}: only the learned models "
                              f"({', '.join(learned) or 'none installed'}) take a checkpoint")
    overrides = tuple((str(k), v) for k, v in env_overrides.items())
    exp = Experiment(name=f.name, env_config=f.env.config, overrides=overrides,
                     models=f.models, horizons=f.horizons, scenarios=f.scenarios, runs=f.runs,
                     seed=f.seed, milp=f.milp, figures=figures,
                     checkpoints=tuple(checkpoints.items()), recordings=tuple(recordings),
                     workers=f.workers, out=f.out, source=src)
    try:
        exp.env(f.horizons[0])
    except ConfigError as exc:
        raise ConfigError(f"{src}: env: {exc}") from None
    held_out = set(range(f.seed, f.seed + f.scenarios))
    for what, seeds in _seen_in_training():
        if held_out.intersection(seeds):
            raise ConfigError(f"{src}: seed: scenario seeds {f.seed}..{f.seed + f.scenarios - 1}"
                              f" overlap the {what} seeds {min(seeds)}..{max(seeds)}; use "
                              f"held-out seeds")
    return exp


def _seen_in_training() -> list[tuple[str, list[int]]]:
    """(what, scenario seeds) the learners train and validate on (the `training` section of
    config/learners.yaml, bee_agents.config)."""
    t = load_learner_config().training
    return [("training", t.episode_seeds(0, t.episodes)), ("validation", t.validation_seeds())]


def _names(value: Any, key: str, src: str, choices: tuple[str, ...]) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{src}: {key}: expected a list of names, got {show(value)}")
    for i, v in enumerate(value):
        if v not in choices:
            raise ConfigError(f"{src}: {key}[{i}]: expected one of {', '.join(choices)}, "
                              f"got {v!r}")
    return tuple(dict.fromkeys(value))
