"""Configuration: YAML files under config/ hold every value; these dataclasses are the schema.

A config is loaded from a file (which may `extends:` another), overridden by `--set key=value`
pairs, and validated field by field. Every problem is a one-line `ConfigError` that names the
file and the dotted key, so the command line can print it and exit instead of a traceback.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml


class ConfigError(ValueError):
    """A config problem, phrased as one line: `<file>: <key>: <what is wrong>`."""


def _spec(lo: float | None = None, hi: float | None = None, choices: tuple = (), *,
          lo_open: bool = False) -> Any:
    return field(metadata={"lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open})


# ---------------------------------------------------------------------------- schema

@dataclass(frozen=True)
class EnvConfig:
    grid: int = _spec(3, 1000)
    bees: int = _spec(1, 1000)
    flowers: int = _spec(1, 100000)
    horizon: int = _spec(1, 1000000)
    assignment: str = _spec(choices=("reachable", "random"))
    max_tasks: int = _spec(1, 100000)
    max_orphans: int = _spec(1, 100000)


@dataclass(frozen=True)
class FlowerConfig:
    pollen: tuple[int, int] = _spec(0, 1000000)
    priorities: tuple[float, ...] = _spec(0.0, 1.0)
    priority_weights: tuple[float, ...] = _spec(0.0, None)
    window_start: tuple[float, float] = _spec(0.0, 1.0)
    window_length: tuple[float, float] = _spec(0.0, 1.0)
    hard_fraction: float = _spec(0.0, 1.0)
    soft_early_yield: float = _spec(0.0, 1.0)
    soft_late_yield: float = _spec(0.0, 1.0)


@dataclass(frozen=True)
class CostConfig:
    do_nothing: int = _spec(0, 1000000)
    offload: int = _spec(0, 1000000)
    recharge: int = _spec(0, 1000000)
    harvest: int = _spec(0, 1000000)


@dataclass(frozen=True)
class BeeConfig:
    energy_max: int = _spec(1, 10**9)
    energy_min: int = _spec(0, 10**9)
    capacity: int = _spec(1, 10**9)
    cost: CostConfig


@dataclass(frozen=True)
class FailureConfig:
    fraction: float = _spec(0.0, 1.0)
    onset: tuple[float, float] = _spec(0.0, 1.0)
    p_fail: float = _spec(0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class CooperationConfig:
    low: float = _spec()
    alt: float = _spec()
    same: float = _spec()
    none: float = _spec()


@dataclass(frozen=True)
class RewardConfig:
    harvest: float = _spec()
    groom: float = _spec()
    do_nothing: float = _spec()
    missed_harvest: float = _spec()
    missed_offload: float = _spec()
    missed_recharge: float = _spec()
    hard_deadline: float = _spec()
    cooperation: CooperationConfig
    useful_offload_above: float = _spec(0.0, 1.0)
    useful_recharge_below: float = _spec(0.0, 1.0)
    low_energy_below: float = _spec(0.0, 1.0)
    pay_lost_pollen: bool = _spec()


@dataclass(frozen=True)
class RetaskConfig:
    adopt_threshold: float = _spec(0.0, 1.0)


@dataclass(frozen=True)
class GreedyConfig:
    recharge_below: float = _spec(0.0, 1.0)
    offload_above: float = _spec(0.0, 1.0)


@dataclass(frozen=True)
class DDQNConfig:
    gamma: float = _spec(0.0, 1.0)
    lr_worker: float = _spec(0.0, 1.0, lo_open=True)
    lr_goal: float = _spec(0.0, 1.0, lo_open=True)
    buffer: int = _spec(1, 10**9)
    batch: int = _spec(1, 10**6)
    epsilon_start: float = _spec(0.0, 1.0)
    epsilon_end: float = _spec(0.0, 1.0)
    epsilon_fraction: float = _spec(0.0, 1.0, lo_open=True)
    target_update: int = _spec(1, 10**9)
    grad_clip: float = _spec(0.0, None, lo_open=True)
    embed_dim: int = _spec(8, 65536)
    heads: int = _spec(1, 1024)
    learning_starts: int = _spec(1, 10**9)
    update_every: int = _spec(1, 10**6)
    reward_scale: float = _spec(0.0, None, lo_open=True)
    resource_goal_mask: bool = _spec()
    distance_shaping: bool = _spec()
    pos_freqs: int = _spec(1, 64)
    query_dim: int = _spec(1, 65536)
    time_scale: float = _spec(1.0, None, lo_open=True)
    harvest_range: float = _spec(0.0, None)


@dataclass(frozen=True)
class PGConfig:
    gamma: float = _spec(0.0, 1.0)
    lr: float = _spec(0.0, 1.0, lo_open=True)
    update_interval: int = _spec(1, 10**9)
    value_coef: float = _spec(0.0, None)
    entropy_coef: float = _spec(0.0, None)
    grad_clip: float = _spec(0.0, None, lo_open=True)
    embed_dim: int = _spec(8, 65536)
    heads: int = _spec(1, 1024)
    reward_scale: float = _spec(0.0, None, lo_open=True)
    normalize_advantage: bool = _spec()
    resource_goal_mask: bool = _spec()
    distance_shaping: bool = _spec()
    retask_coef: float = _spec(0.0, None)
    pos_freqs: int = _spec(1, 64)
    query_dim: int = _spec(1, 65536)
    time_scale: float = _spec(1.0, None, lo_open=True)
    harvest_range: float = _spec(0.0, None)
    act: str = _spec(choices=("sample", "mode"))


@dataclass(frozen=True)
class TrainingConfig:
    episodes: int = _spec(1, 10**9)
    seed: int = _spec(0, 2**63 - 1)
    envs: int = _spec(1, 100000)
    horizons: tuple[int, ...] = _spec(1, 1000000)
    eval_every: int = _spec(1, 10**9)
    eval_scenarios: int = _spec(1, 100000)
    eval_seed: int = _spec(0, 2**63 - 1)
    threads: int = _spec(1, 1024)
    save_dtype: str = _spec(choices=("float32", "float16"))
    keep: str = _spec(choices=("best", "last"))


@dataclass(frozen=True)
class RetaskNetConfig:
    embed_dim: int = _spec(4, 65536)
    heads: int = _spec(1, 1024)
    lr: float = _spec(0.0, 1.0, lo_open=True)
    l2: float = _spec(0.0, None)
    epochs: int = _spec(1, 10**6)
    batch: int = _spec(1, 10**7)
    label_scenarios: int = _spec(1, 10**6)
    label_margin: float = _spec(0.0, None)
    path_scale: float = _spec(0.0, None, lo_open=True)
    unreachable_detour: float = _spec(0.0, None)
    urgent_above: float = _spec(0.0, 1.0)
    seed: int = _spec(0, 2**63 - 1)


@dataclass(frozen=True)
class EvaluationConfig:
    horizons: tuple[int, ...] = _spec(1, 1000000)
    scenarios: int = _spec(1, 10**6)
    runs: int = _spec(1, 10**6)
    seed: int = _spec(0, 2**63 - 1)


@dataclass(frozen=True)
class Config:
    env: EnvConfig
    flowers: FlowerConfig
    bee: BeeConfig
    failures: FailureConfig
    reward: RewardConfig
    retask: RetaskConfig
    greedy: GreedyConfig
    ddqn: DDQNConfig
    pg: PGConfig
    training: TrainingConfig
    retask_net: RetaskNetConfig
    evaluation: EvaluationConfig
    source: str = field(default="<dict>", compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The plain nested dict this config was built from (round-trips through `from_dict`)."""
        out = dataclasses.asdict(self)
        out.pop("source")
        return _lists(out)

    def replace(self, **overrides: Any) -> "Config":
        """A copy with dotted-key overrides, e.g. `cfg.replace(**{"env.horizon": 400})`."""
        tree = self.to_dict()
        for key, value in overrides.items():
            _set_dotted(tree, key, value, self.source)
        return from_dict(tree, self.source)


def _lists(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _lists(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_lists(v) for v in obj]
    return obj


# ---------------------------------------------------------------------------- validation

def from_dict(tree: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Build and validate a Config from a nested mapping; raises ConfigError naming the key."""
    cfg = _build(Config, tree, "", source, skip=("source",))
    cfg = dataclasses.replace(cfg, source=source)
    _check_relations(cfg)
    return cfg


def from_record(tree: Mapping[str, Any], source: str = "<record>") -> Config:
    """A config stored with a checkpoint, perhaps by an older version: a key added since
    takes its value from config/default.yaml (a checkpoint needs only the keys that shape its
    networks, which it holds); an unknown key or a bad value is still a one-line error."""
    return from_dict(_merge(load_config().to_dict(), tree), source)


def _build(cls: type, tree: Any, prefix: str, source: str, skip: tuple = ()) -> Any:
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{source}: {prefix.rstrip('.') or '<top>'}: expected a mapping, "
                          f"got {_show(tree)}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in skip]
    for key in tree:
        if key not in names:
            raise ConfigError(f"{source}: {prefix}{key}: unknown key "
                              f"(known here: {', '.join(names)})")
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        key = prefix + f.name
        if f.name not in tree:
            raise ConfigError(f"{source}: {key}: missing")
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            values[f.name] = _build(hint, tree[f.name], key + ".", source)
        else:
            values[f.name] = _check_value(tree[f.name], hint, f.metadata, key, source)
    return cls(**values)


def _check_value(value: Any, hint: Any, meta: Mapping[str, Any], key: str, source: str) -> Any:
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {key}: expected a list, got {_show(value)}")
        variadic = len(args) == 2 and args[1] is Ellipsis
        if not variadic and len(value) != len(args):
            raise ConfigError(f"{source}: {key}: expected a list of {len(args)}, got {len(value)}")
        if variadic and not value:
            raise ConfigError(f"{source}: {key}: expected a non-empty list")
        item = args[0]
        items = tuple(_check_scalar(v, item, meta, f"{key}[{i}]", source)
                      for i, v in enumerate(value))
        if not variadic and len(items) == 2 and items[0] > items[1]:
            raise ConfigError(f"{source}: {key}: expected [low, high] with low <= high, "
                              f"got {list(items)}")
        return items
    return _check_scalar(value, hint, meta, key, source)


def _check_scalar(value: Any, kind: type, meta: Mapping[str, Any], key: str, source: str) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {key}: expected true or false, got {_show(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {key}: expected an integer, got {_show(value)}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {key}: expected a number, got {_show(value)}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{source}: {key}: expected a finite number, got {value}")
    elif kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{source}: {key}: expected a string, got {_show(value)}")
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices", ())
    if choices and value not in choices:
        raise ConfigError(f"{source}: {key}: expected one of {', '.join(choices)}, "
                          f"got {_show(value)}")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        op = ">" if meta.get("lo_open") else ">="
        raise ConfigError(f"{source}: {key}: expected a value {op} {lo}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(f"{source}: {key}: expected a value <= {hi}, got {value}")
    return value


def _check_relations(cfg: Config) -> None:
    """Rules that tie two keys together; the error names the key to change."""
    src = cfg.source
    e, fl, b = cfg.env, cfg.flowers, cfg.bee
    if e.bees > e.grid:
        raise ConfigError(f"{src}: env.bees: bees start on distinct rows, so at most "
                          f"env.grid={e.grid}, got {e.bees}")
    if e.flowers > e.grid * e.grid:
        raise ConfigError(f"{src}: env.flowers: flowers sit on distinct cells, so at most "
                          f"{e.grid * e.grid} on a {e.grid}x{e.grid} grid, got {e.flowers}")
    if len(fl.priority_weights) != len(fl.priorities):
        raise ConfigError(f"{src}: flowers.priority_weights: expected one weight per priority "
                          f"({len(fl.priorities)}), got {len(fl.priority_weights)}")
    if sum(fl.priority_weights) <= 0:
        raise ConfigError(f"{src}: flowers.priority_weights: expected a positive sum")
    if b.energy_min >= b.energy_max:
        raise ConfigError(f"{src}: bee.energy_min: expected less than bee.energy_max="
                          f"{b.energy_max}, got {b.energy_min}")
    if cfg.ddqn.epsilon_end > cfg.ddqn.epsilon_start:
        raise ConfigError(f"{src}: ddqn.epsilon_end: expected <= ddqn.epsilon_start")
    for name in ("ddqn", "pg", "retask_net"):
        sec = getattr(cfg, name)
        if sec.embed_dim % sec.heads:
            raise ConfigError(f"{src}: {name}.heads: must divide {name}.embed_dim="
                              f"{sec.embed_dim}, got {sec.heads}")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# ---------------------------------------------------------------------------- loading

def config_dir() -> Path:
    """Where the shipped presets live: the checkout's config/, or the installed share dir."""
    env = os.environ.get("BEE_SIM_CONFIG_DIR")
    candidates = [Path(env)] if env else []
    candidates += [Path(__file__).resolve().parents[1] / "config",
                   Path(sys.prefix) / "share" / "bee_sim" / "config"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "bee_sim" / "config")
    for path in candidates:
        if (path / "default.yaml").is_file():
            return path
    raise ConfigError(f"<config>: default.yaml: not found in {', '.join(map(str, candidates))}")


def resolve_path(name: str | os.PathLike | None) -> Path:
    """A path as given, or a preset name such as `all_hard` looked up in config_dir()."""
    if name is None:
        return config_dir() / "default.yaml"
    path = Path(name)
    if path.is_file():
        return path
    for candidate in (config_dir() / path, config_dir() / f"{path}.yaml"):
        if candidate.is_file():
            return candidate
    raise ConfigError(f"{name}: no such config file or preset (presets are in {config_dir()})")


def _read_tree(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: extends: loops back to itself")
    try:
        tree = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "?"
        raise ConfigError(f"{path}: {where}: not valid YAML") from None
    tree = {} if tree is None else tree
    if not isinstance(tree, dict):
        raise ConfigError(f"{path}: <top>: expected a mapping, got {_show(tree)}")
    base = tree.pop("extends", None)
    if base is None:
        return tree
    if not isinstance(base, str):
        raise ConfigError(f"{path}: extends: expected a file name, got {_show(base)}")
    parent = _read_tree(path.parent / base, seen + (path,))
    return _merge(parent, tree)


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _set_dotted(tree: dict[str, Any], key: str, value: Any, source: str) -> None:
    parts = key.split(".")
    node = tree
    for i, part in enumerate(parts[:-1]):
        child = node.get(part)
        if not isinstance(child, dict):
            raise ConfigError(f"{source}: {'.'.join(parts[:i + 1])}: unknown section")
        node = child
    if parts[-1] not in node:
        raise ConfigError(f"{source}: {key}: unknown key")
    node[parts[-1]] = value


def parse_override(text: str) -> tuple[str, Any]:
    """`env.grid=20` -> ("env.grid", 20); the value is read as YAML (numbers, lists, strings)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set {text}: expected key=value, e.g. --set env.grid=20")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        raise ConfigError(f"--set {text}: the value is not valid YAML") from None
    return key.strip(), value


def load_config(path: str | os.PathLike | None = None,
                overrides: Iterable[str] | Mapping[str, Any] = ()) -> Config:
    """Load a config file (default: config/default.yaml), apply overrides, validate."""
    file = resolve_path(path)
    tree = _read_tree(file)
    cfg = from_dict(tree, str(file))  # errors in the file name the file
    pairs = list(overrides.items() if isinstance(overrides, Mapping)
                 else map(parse_override, overrides))
    if not pairs:
        return cfg
    for key, value in pairs:
        _set_dotted(tree, key, value, "--set")
    return dataclasses.replace(from_dict(tree, "--set"), source=str(file))  # errors name --set
