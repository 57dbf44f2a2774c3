"""The experiment file of `bee-sim evaluate` (config/experiment.yaml): schema and loader.

One YAML file selects the models, the environment (a config file or preset plus dotted-key
overrides), the horizon sweep, scenarios and runs per cell, the MILP solver, the figures and
the recordings to compare. It is read with bee_sim.config's machinery (`extends:`, typed
fields, ranges), so every problem is a one-line `ConfigError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

# the schema machinery of bee_sim.config, reused so both files read and fail alike
from ..config import (Config, ConfigError, _build, _read_tree, _set_dotted, _spec, _show,
                      load_config, parse_override)

POLICY_MODELS = ("random", "greedy", "ddqn", "pg")
LEARNED = ("ddqn", "pg")
MILP_MODELS = ("milp_paper", "milp_oracle", "milp_static")
FIGURES = ("pollen", "efficiency", "hd_percent", "flowers")


@dataclass(frozen=True)
class EnvSpec:
    config: str = _spec()               # config file or preset (e.g. default, all_hard)


@dataclass(frozen=True)
class MilpSpec:
    solver: str = _spec(choices=("cbc", "highs"))
    time_limit: float = _spec(0.0, None, lo_open=True)   # seconds per solve
    gap: float = _spec(0.0, 1.0)                         # relative gap to stop at (0: optimal)


@dataclass(frozen=True)
class _Fields:
    name: str = _spec()
    env: EnvSpec
    models: tuple[str, ...] = _spec()
    horizons: tuple[int, ...] = _spec(1, 1000000)
    scenarios: int = _spec(1, 100000)
    runs: int = _spec(1, 10000)
    seed: int = _spec(0, 2**62)
    milp: MilpSpec
    workers: int = _spec(0, 4096)
    out: str = _spec()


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
    out: str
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
    """The models an experiment may name: ours, and any policy registered in make_policy."""
    from ..policies import POLICIES
    return tuple(dict.fromkeys(POLICY_MODELS + tuple(POLICIES) + MILP_MODELS))


def load_experiment(path: str | os.PathLike, overrides: Iterable[str] = ()) -> Experiment:
    """Read, override (`key=value`, as `--set`) and validate an experiment file."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"{path}: no such experiment file")
    tree = _read_tree(file)
    src = str(file)
    for text in overrides:
        key, value = parse_override(text)
        _set_dotted(tree, key, value, "--set")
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
                          f"got {_show(env_overrides)}")
    figures = _names(tree.pop("figures", []), "figures", src, FIGURES)
    checkpoints = tree.pop("checkpoints", None) or {}
    if not isinstance(checkpoints, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in checkpoints.items()):
        raise ConfigError(f"{src}: checkpoints: expected a mapping of model: file")
    recordings = tree.pop("recordings", None) or []
    if not isinstance(recordings, list) or not all(isinstance(r, str) for r in recordings):
        raise ConfigError(f"{src}: recordings: expected a list of .mcap paths")
    f = _build(_Fields, tree, "", src)

    known = known_models()
    for i, m in enumerate(f.models):
        if m not in known:
            raise ConfigError(f"{src}: models[{i}]: unknown model {m!r} (known: "
                              f"{', '.join(known)})")
    if len(set(f.models)) != len(f.models):
        raise ConfigError(f"{src}: models: a model is listed twice")
    if list(f.horizons) != sorted(set(f.horizons)):
        raise ConfigError(f"{src}: horizons: expected increasing values without repeats")
    for name in checkpoints:
        if name not in LEARNED:
            raise ConfigError(f"{src}: checkpoints.{name}: only the learned models "
                              f"({', '.join(LEARNED)}) take a checkpoint")
    overrides = tuple((str(k), v) for k, v in env_overrides.items())
    exp = Experiment(name=f.name, env_config=f.env.config, overrides=overrides,
                     models=f.models, horizons=f.horizons, scenarios=f.scenarios, runs=f.runs,
                     seed=f.seed, milp=f.milp, figures=figures,
                     checkpoints=tuple(checkpoints.items()), recordings=tuple(recordings),
                     workers=f.workers, out=f.out, source=src)
    try:
        cfg = exp.env(f.horizons[0])
    except ConfigError as exc:
        raise ConfigError(f"{src}: env: {exc}") from None
    for what, lo, n in _seen_in_training(cfg):
        if f.seed < lo + n and lo < f.seed + f.scenarios:
            raise ConfigError(f"{src}: seed: scenario seeds {f.seed}..{f.seed + f.scenarios - 1}"
                              f" overlap the {what} seeds {lo}..{lo + n - 1}; use held-out seeds")
    return exp


TRAIN_SEED_STRIDE = 1_000_003  # bee_agents: training episode seeds are seed*stride + episode


def _seen_in_training(cfg: Config) -> list[tuple[str, int, int]]:
    """(what, first seed, count) of the scenario seeds the learners train and validate on."""
    t = cfg.training
    out = [("training", t.seed * TRAIN_SEED_STRIDE, t.episodes)]
    if hasattr(t, "eval_seed"):
        out.append(("validation", t.eval_seed, getattr(t, "eval_scenarios", 1)))
    return out


def _names(value: Any, key: str, src: str, choices: tuple[str, ...]) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{src}: {key}: expected a list of names, got {_show(value)}")
    for i, v in enumerate(value):
        if v not in choices:
            raise ConfigError(f"{src}: {key}[{i}]: expected one of {', '.join(choices)}, "
                              f"got {v!r}")
    return tuple(dict.fromkeys(value))
