"""The world's configuration: YAML files under config/ hold every value; these dataclasses are
the schema.

A config is loaded from a file (which may `extends:` another), overridden by `--set key=value`
pairs, and validated field by field (bee_sim.schema). Every problem is a one-line
`ConfigError` that names the file and the dotted key, so the command line can print it and
exit instead of a traceback; that includes a world too big to allocate (`WORLD_BYTES_CAP`,
refused before anything is) and a YAML file too big, too deep or with aliases
(bee_sim.schema). It holds the world's settings only: the grid, the bees, the flowers, the
failures, the reward, the claim rule and the greedy reference policy. The learners' settings
live with the learners (bee_agents.config), the study's in its experiment file
(bee_sim.study.spec).
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Iterable, Mapping
from dataclasses import field
from pathlib import Path
from typing import Any

from .schema import (
    ConfigError,
    build,
    merge,
    override_pairs,
    read_tree,
    schema,
    set_dotted,
    to_tree,
)
from .schema import spec as _spec

__all__ = [
    "LEGACY_SECTIONS",
    "WORLD_BYTES_CAP",
    "Config",
    "ConfigError",
    "config_dir",
    "from_dict",
    "from_record",
    "load_config",
    "resolve_path",
    "shipped_dirs",
    "world_bytes",
    "world_tree",
]

# ---------------------------------------------------------------------------- size

# One scenario's world (bee_sim.core.World, with the observation it hands out) must fit this,
# so a config that cannot be allocated is refused in one line when it is read, not with a
# MemoryError mid-run. The paper's largest worlds (grid 50, 50 bees, 1,000 flowers, a task
# and an orphan slot per flower) need about 11 MiB; a batch of B scenarios (a batched env, a
# learner) needs B times as much. docs/rules.md ("Config bounds") says how the estimate is made.
WORLD_BYTES_CAP = 256 << 20

# Bytes per item, by what the world's arrays scale with (bee_sim.core.world); counted from
# its arrays, rounded up. The config cannot import the core (tests/test_layers.py), so
# tests/test_config.py checks these against a built World.
_SLOT_BYTES = 128    # per task slot of a bee, beside its reach row (env.grid bools): the
#                      flower's 9 float32 features in the state and the observation, 5 int64/
#                      float64 (ids twice, window, pollen), 7 flags
_ORPHAN_BYTES = 40   # per orphan slot a bee sees: 9 float32 features and a mask byte
_FLOWER_BYTES = 128  # per flower: 9 float32 features, 10 int64/float64, 3 flags
_BEE_BYTES = 256     # per bee: position, energy, load, failure, 7 float32 features, ...


def world_bytes(env: EnvConfig) -> dict[str, int]:
    """About how many bytes one scenario's world needs, by part (their sum is the total)."""
    n = env.bees
    return {"task slots": n * env.max_tasks * (env.grid + _SLOT_BYTES),
            "orphan slots": n * env.max_orphans * _ORPHAN_BYTES,
            "flowers": env.flowers * _FLOWER_BYTES,
            "bees": n * _BEE_BYTES}


def _size(n: float) -> str:
    value, unit = (n / 2**30, "GiB") if n >= 2**30 else (n / 2**20, "MiB")
    return f"{value:.1f}".removesuffix(".0") + f" {unit}"


def _check_size(e: EnvConfig, source: str) -> None:
    """Refuse a world one scenario of which needs over WORLD_BYTES_CAP, naming the largest
    factor of its largest part."""
    parts = world_bytes(e)
    total = sum(parts.values())
    if total <= WORLD_BYTES_CAP:
        return
    part = max(parts, key=lambda p: parts[p])
    factors: dict[str, int]
    if part == "task slots":
        factors = {"bees": e.bees, "max_tasks": e.max_tasks, "grid": e.grid}
        detail = (f"env.bees {e.bees} x env.max_tasks {e.max_tasks} task slots x "
                  f"(env.grid {e.grid} + {_SLOT_BYTES}) bytes")
    elif part == "orphan slots":
        factors = {"bees": e.bees, "max_orphans": e.max_orphans}
        detail = (f"env.bees {e.bees} x env.max_orphans {e.max_orphans} orphan slots x "
                  f"{_ORPHAN_BYTES} bytes")
    else:   # not reachable within the fields' ranges; kept so the message is always right
        factors = {part: getattr(e, part)}
        detail = f"{part}: {_size(parts[part])}"
    key = max(factors, key=lambda k: factors[k])
    raise ConfigError(f"{source}: env.{key}: one scenario's world needs about {_size(total)} "
                      f"(mostly {detail}), over the cap of {_size(WORLD_BYTES_CAP)} per "
                      f"scenario; lower env.{key}")


# ---------------------------------------------------------------------------- schema

@schema
class EnvConfig:
    grid: int = _spec(3, 1000)
    bees: int = _spec(1, 1000)
    flowers: int = _spec(1, 100000)
    horizon: int = _spec(1, 1000000)
    assignment: str = _spec(choices=("reachable", "random"))
    max_tasks: int = _spec(1, 100000)
    max_orphans: int = _spec(1, 100000)
    action_mask: str = _spec(choices=("rules", "pays"))
    steps_left_scale: int = _spec(1, 10**9)


@schema
class FlowerConfig:
    pollen: tuple[int, int] = _spec(0, 1000000)
    priorities: tuple[float, ...] = _spec(0.0, 1.0)
    priority_weights: tuple[float, ...] = _spec(0.0, None)
    window_start: tuple[float, float] = _spec(0.0, 1.0)
    window_length: tuple[float, float] = _spec(0.0, 1.0)
    window_steps: tuple[int, int] = _spec(0, 10**6)   # [0, 0]: off (window_length applies)
    hard_fraction: float = _spec(0.0, 1.0)
    soft_early_yield: float = _spec(0.0, 1.0)
    soft_late_yield: float = _spec(0.0, 1.0)

    def check(self, source: str) -> None:
        lo, hi = self.window_steps
        if hi > 0 and lo < 1:
            raise ConfigError(f"{source}: flowers.window_steps: a window holds at least one "
                              f"step, so expected [0, 0] (off) or a low of 1 or more, "
                              f"got {[lo, hi]}")


@schema
class CostConfig:
    do_nothing: int = _spec(0, 1000000)
    offload: int = _spec(0, 1000000)
    recharge: int = _spec(0, 1000000)
    harvest: int = _spec(0, 1000000)


@schema
class BeeConfig:
    energy_max: int = _spec(1, 10**9)
    energy_min: int = _spec(0, 10**9)
    capacity: int = _spec(1, 10**9)
    cost: CostConfig


@schema
class FailureConfig:
    fraction: float = _spec(0.0, 1.0)
    onset: tuple[float, float] = _spec(0.0, 1.0)
    p_fail: float = _spec(0.0, 1.0, lo_open=True)
    together: bool = _spec()   # true: the failing bees of a scenario share one failure step


@schema
class CooperationConfig:
    low: float = _spec()
    alt: float = _spec()
    same: float = _spec()
    none: float = _spec()


@schema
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


@schema
class RetaskConfig:
    adopt_threshold: float = _spec(0.0, 1.0)


@schema
class GreedyConfig:
    recharge_below: float = _spec(0.0, 1.0)
    offload_above: float = _spec(0.0, 1.0)


@schema
class Config:
    env: EnvConfig
    flowers: FlowerConfig
    bee: BeeConfig
    failures: FailureConfig
    reward: RewardConfig
    retask: RetaskConfig
    greedy: GreedyConfig
    source: str = field(default="<dict>", compare=False)

    def to_dict(self) -> dict[str, Any]:
        """The plain nested dict this config was built from (round-trips through `from_dict`)."""
        return to_tree(self, skip=("source",))

    def replace(self, **overrides: Any) -> Config:
        """A copy with dotted-key overrides, e.g. `cfg.replace(**{"env.horizon": 400})`."""
        tree = self.to_dict()
        for key, value in overrides.items():
            set_dotted(tree, key, value, self.source)
        return from_dict(tree, self.source)

    def check(self, source: str) -> None:
        """Rules that tie two keys together; the error names the key to change."""
        e, fl, b = self.env, self.flowers, self.bee
        if e.bees > e.grid:
            raise ConfigError(f"{source}: env.bees: bees start on distinct rows, so at most "
                              f"env.grid={e.grid}, got {e.bees}")
        if e.flowers > e.grid * e.grid:
            raise ConfigError(f"{source}: env.flowers: flowers sit on distinct cells, so at "
                              f"most {e.grid * e.grid} on a {e.grid}x{e.grid} grid, "
                              f"got {e.flowers}")
        for key, holds in (("max_tasks", "a bee's task set"), ("max_orphans", "the orphan list")):
            if getattr(e, key) > e.grid * e.grid:
                raise ConfigError(f"{source}: env.{key}: {holds} holds distinct flowers, one a "
                                  f"cell, so at most {e.grid * e.grid} slots on a "
                                  f"{e.grid}x{e.grid} grid, got {getattr(e, key)}")
        _check_size(e, source)
        if len(fl.priority_weights) != len(fl.priorities):
            raise ConfigError(f"{source}: flowers.priority_weights: expected one weight per "
                              f"priority ({len(fl.priorities)}), got {len(fl.priority_weights)}")
        if sum(fl.priority_weights) <= 0:
            raise ConfigError(f"{source}: flowers.priority_weights: expected a positive sum")
        if b.energy_min >= b.energy_max:
            raise ConfigError(f"{source}: bee.energy_min: expected less than bee.energy_max="
                              f"{b.energy_max}, got {b.energy_min}")
        if b.energy_max - b.energy_min < b.cost.recharge:
            raise ConfigError(f"{source}: bee.cost.recharge: a bee keeps the energy for a "
                              f"recharge, so at most bee.energy_max - bee.energy_min="
                              f"{b.energy_max - b.energy_min}, got {b.cost.recharge}")


# ---------------------------------------------------------------------------- records

# Sections a config record held before the learners' and the study's settings moved to their
# owners (bee_agents.config, bee_retask.config, bee_sim.study.spec): a record that still has
# them (an older checkpoint or recording) is read without them.
LEGACY_SECTIONS = ("ddqn", "pg", "training", "retask_net", "evaluation")


def from_dict(tree: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Build and validate a Config from a nested mapping; raises ConfigError naming the key."""
    cfg = build(Config, tree, source, skip=("source",))
    return dataclasses.replace(cfg, source=source)


def world_tree(tree: Mapping[str, Any]) -> dict[str, Any]:
    """The world's sections of a record that may also hold the legacy learner sections."""
    return {k: v for k, v in tree.items() if k not in LEGACY_SECTIONS}


def from_record(tree: Mapping[str, Any], source: str = "<record>") -> Config:
    """A config stored with a checkpoint or a recording, perhaps by an older version: a key
    added since takes its value from config/default.yaml (the record fixes the world it
    describes), a legacy learner section is left out; an unknown key or a bad value is still
    a one-line error."""
    return from_dict(merge(load_config().to_dict(), world_tree(tree)), source)


# ---------------------------------------------------------------------------- loading

def shipped_dirs(name: str) -> list[Path]:
    """Where a folder the package ships (config, checkpoints) may be, in the order to look:
    the checkout's (a symlink install shares it), then share/bee_sim/<name> of this Python
    prefix and of every ament prefix."""
    prefixes = [sys.prefix, *(p for p in os.environ.get("AMENT_PREFIX_PATH", "")
                               .split(os.pathsep) if p)]
    return [Path(__file__).resolve().parents[1] / name,
            *(Path(prefix) / "share" / "bee_sim" / name for prefix in prefixes)]


def config_dir() -> Path:
    """Where the shipped presets live: $BEE_SIM_CONFIG_DIR, the checkout's config/, or the
    installed share dir."""
    env = os.environ.get("BEE_SIM_CONFIG_DIR")
    candidates = [Path(env)] if env else []
    candidates += shipped_dirs("config")
    for path in candidates:
        if (path / "default.yaml").is_file():
            return path
    raise ConfigError(f"<config>: default.yaml: not found in {', '.join(map(str, candidates))}")


def resolve_path(name: str | os.PathLike[str] | None) -> Path:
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


def load_config(path: str | os.PathLike[str] | None = None,
                overrides: Iterable[str] | Mapping[str, Any] = ()) -> Config:
    """Load a config file (default: config/default.yaml), apply overrides, validate."""
    file = resolve_path(path)
    tree = read_tree(file)
    cfg = from_dict(tree, str(file))  # errors in the file name the file
    pairs = override_pairs(overrides)
    if not pairs:
        return cfg
    for key, value in pairs:
        set_dotted(tree, key, value, "--set")
    return dataclasses.replace(from_dict(tree, "--set"), source=str(file))  # errors name --set
