"""Config files: every preset loads; every mistake is one line naming the file and the key."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from bee_sim.config import (
    LEGACY_SECTIONS,
    WORLD_BYTES_CAP,
    ConfigError,
    config_dir,
    from_dict,
    from_record,
    load_config,
    world_bytes,
)
from bee_sim.schema import MAX_EXTENDS, MAX_FILE_BYTES, parse_override, read_tree

# world presets; experiment*.yaml (bee_sim.study) and learners*.yaml (bee_agents) are files
# of other owners with schemas of their own
PRESETS = sorted(p.stem for p in config_dir().glob("*.yaml")
                 if not p.stem.startswith(("experiment", "learners")))


@pytest.mark.parametrize("preset", PRESETS)
def test_every_shipped_preset_loads(preset):
    assert load_config(preset).env.grid >= 3


def test_defaults_hold_the_papers_tables(default_cfg):
    c = default_cfg
    assert (c.env.grid, c.env.bees, c.env.flowers) == (12, 10, 100)
    assert (c.bee.energy_max, c.bee.capacity, c.failures.fraction) == (2000, 100, 0.3)
    assert (c.bee.cost.do_nothing, c.bee.cost.offload, c.bee.cost.recharge,
            c.bee.cost.harvest) == (1, 5, 5, 10)
    assert c.flowers.priorities == (0.3, 0.6, 0.99)


def test_the_world_config_holds_the_world_only(default_cfg):
    """Learner and study settings live with their owners, so a Scenario message or a cache
    key built from the world's config changes only when the world does."""
    assert set(default_cfg.to_dict()) == {"env", "flowers", "bee", "failures", "reward",
                                          "retask", "greedy"}
    with pytest.raises(ConfigError, match=r"--set: ddqn: unknown section"):
        load_config(None, ["ddqn.lr_goal=0.1"])


def test_an_older_record_with_learner_sections_still_reads(default_cfg):
    """A checkpoint or recording written before the split holds ddqn/pg/... sections, and may
    lack keys added since: both are tolerated, nothing else is."""
    tree = default_cfg.to_dict()
    del tree["flowers"]["soft_early_yield"]
    old = dict(tree, **{name: {"anything": 1} for name in LEGACY_SECTIONS})
    assert from_record(old, "old.pt").to_dict() == default_cfg.to_dict()
    with pytest.raises(ConfigError, match=r"old\.pt: nope: unknown key"):
        from_record(dict(tree, nope={}), "old.pt")


def test_presets_extend_the_default():
    assert load_config("all_hard").flowers.hard_fraction == 1.0
    assert load_config("all_hard").env == load_config().env


def test_overrides_apply_and_are_validated():
    cfg = load_config(None, ["env.grid=20", "flowers.pollen=[5, 9]"])
    assert cfg.env.grid == 20 and cfg.flowers.pollen == (5, 9)


@pytest.mark.parametrize("text, expected", [
    ("env:\n  gird: 12\n", "bad.yaml: env.gird: unknown key"),
    ("env:\n  grid: twelve\n", "bad.yaml: env.grid: expected an integer, got 'twelve'"),
    ("env:\n  grid: 1\n", "bad.yaml: env.grid: expected a value >= 3, got 1"),
    ("flowers:\n  hard_fraction: 1.5\n",
     "bad.yaml: flowers.hard_fraction: expected a value <= 1.0"),
    ("env:\n  assignment: nearest\n",
     "bad.yaml: env.assignment: expected one of reachable, random"),
    ("bee:\n  cost: 3\n", "bad.yaml: bee.cost: expected a mapping, got 3"),
    ("env: [1, 2\n", "bad.yaml: line"),
])
def test_a_bad_file_is_one_line_naming_file_and_key(tmp_path, text, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(f"extends: {config_dir() / 'default.yaml'}\n{text}")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    message = str(err.value)
    assert "\n" not in message
    assert expected in message


@pytest.mark.parametrize("override, expected", [
    ("env.grid=abc", "--set: env.grid: expected an integer"),
    ("env.nope=1", "--set: env.nope: unknown key"),
    ("nope.grid=1", "--set: nope: unknown section"),
    ("env.grid", "expected key=value"),
    ("env.bees=13", "--set: env.bees: bees start on distinct rows"),
])
def test_a_bad_override_names_the_key(override, expected):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert expected in str(err.value)


def test_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")


def test_every_default_value_is_in_the_yaml_not_the_code():
    """The schema has no defaults: a key dropped from default.yaml is an error, not a silent
    value."""
    text = (config_dir() / "default.yaml").read_text().replace("  grid: 12", "")
    path = Path(config_dir()) / "default.yaml"
    assert "grid: 12" in path.read_text()
    with pytest.raises(ConfigError, match=r"env\.grid: missing"):
        from_dict(yaml.safe_load(text), "x.yaml")


# ---------------------------------------------------------------------------- hard presets

HARD_PRESETS = ("window_steps", "tight_energy", "tight_capacity", "tight_resources",
                "failures_together")


@pytest.mark.parametrize("preset", HARD_PRESETS)
def test_hard_presets_keep_the_default_size(preset):
    cfg, default = load_config(preset), load_config()
    assert cfg.env == default.env
    assert cfg.flowers.window_steps == (4, 20)  # long horizons stay hard (docs/presets.md)


def test_new_options_default_to_off(default_cfg):
    assert default_cfg.flowers.window_steps == (0, 0)
    assert default_cfg.failures.together is False


def test_new_options_are_settable_from_the_command_line():
    cfg = load_config(None, ["flowers.window_steps=[2, 10]", "failures.together=true"])
    assert cfg.flowers.window_steps == (2, 10) and cfg.failures.together is True


def test_a_number_in_e_notation_is_a_number_with_or_without_a_dot():
    """YAML 1.1 reads 1e-4 as a string; a user typing --set ...=1e-4 means the number."""
    cfg = load_config(None, ["failures.p_fail=5e-1", "reward.harvest=2.5E+1"])
    assert cfg.failures.p_fail == 0.5 and cfg.reward.harvest == 25.0
    assert parse_override("x=1e-4") == ("x", 1e-4) and parse_override("x=e5") == ("x", "e5")


@pytest.mark.parametrize("override, expected", [
    ("flowers.window_steps=[0, 5]", "--set: flowers.window_steps: a window holds at least one"),
    ("flowers.window_steps=[5, 2]", "--set: flowers.window_steps: expected [low, high]"),
    ("flowers.window_steps=[1.5, 3]", "--set: flowers.window_steps[0]: expected an integer"),
    ("flowers.window_steps=4", "--set: flowers.window_steps: expected a list"),
    ("failures.together=1", "--set: failures.together: expected true or false"),
])
def test_a_bad_new_option_names_the_key(override, expected):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert expected in str(err.value) and "\n" not in str(err.value)


def test_a_record_from_before_the_new_options_reads_them_off(default_cfg):
    tree = default_cfg.to_dict()
    del tree["flowers"]["window_steps"], tree["failures"]["together"]
    assert from_record(tree, "old.pt").to_dict() == default_cfg.to_dict()


# ---------------------------------------------------------------------------- bounds

# A bad config is refused at once, before the world allocates anything or the YAML expands:
# every refusal below is one line naming the key, well under a second.


def _refused(call, *args):
    """The one-line ConfigError `call(*args)` raises, and the seconds it took."""
    start = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        call(*args)
    elapsed = time.perf_counter() - start
    message = str(err.value)
    assert "\n" not in message and len(message) < 300, message
    return message, elapsed


def test_every_config_file_loads_with_its_own_loader():
    """The bounded YAML reader takes every shipped file: the world presets, the learners'
    files (bee_agents) and the experiment file (bee_sim.study), each read by its owner."""
    from bee_agents.config import load_learner_config
    from bee_sim.study.spec import load_experiment
    files = sorted(config_dir().glob("*.yaml"))
    assert len(files) >= 10
    for path in files:
        assert isinstance(read_tree(path), dict)
        if path.stem.startswith("learners"):
            load_learner_config(learners=path)
        elif path.stem.startswith("experiment"):
            load_experiment(path)
        else:
            load_config(path)


def test_a_world_too_big_to_allocate_is_refused_at_once():
    """`--set env.max_tasks=100000` used to pass and die allocating (B, N, grid, K) arrays."""
    message, elapsed = _refused(load_config, None, ["env.max_tasks=100000"])
    assert message.startswith("--set: env.max_tasks: ")
    assert "at most 144 slots on a 12x12 grid, got 100000" in message
    assert elapsed < 1.0


@pytest.mark.parametrize("preset, overrides, cells", [
    (None, {"env.max_tasks": 145}, 144),
    (None, {"env.max_orphans": 145}, 144),
    ("tiny", {"env.max_tasks": 37}, 36),
])
def test_slots_are_at_most_the_cells(preset, overrides, cells):
    (key,) = overrides
    message, _ = _refused(load_config, preset, overrides)
    assert message.startswith(f"--set: {key}: ") and "distinct flowers, one a cell" in message
    assert f"at most {cells} slots" in message
    assert getattr(load_config(preset, {key: cells}).env, key.split(".")[1]) == cells


@pytest.mark.parametrize("override, expected", [
    ("env.grid=2020-13-45", "--set: env.grid: line 1: not valid YAML (month must be in 1..12)"),
    ("env.grid=[1", "--set: env.grid: line 1: not valid YAML"),
    ("env.grid=" + "9" * 5000, "--set: env.grid: line 1: not valid YAML (Exceeds the limit"),
])
def test_an_override_that_is_not_yaml_names_its_key(override, expected):
    message, elapsed = _refused(load_config, None, [override])
    assert message.startswith(expected) and elapsed < 1.0


@pytest.mark.parametrize("overrides, key, needs", [
    ({"env.grid": 1000, "env.bees": 1000, "env.max_tasks": 2000}, "env.max_tasks", "2.1 GiB"),
    ({"env.grid": 1000, "env.bees": 1000, "env.max_orphans": 100000}, "env.max_orphans",
     "3.8 GiB"),
    ({"env.grid": 1000, "env.bees": 800, "env.max_tasks": 400}, "env.grid", "344.9 MiB"),
])
def test_a_world_over_the_size_cap_names_its_largest_key(overrides, key, needs):
    message, elapsed = _refused(load_config, None, overrides)
    assert message.startswith(f"--set: {key}: one scenario's world needs about {needs}")
    assert "over the cap of 256 MiB per scenario" in message and elapsed < 1.0


@pytest.mark.parametrize("overrides", [
    # the paper's larger worlds, with a task slot and an orphan slot per flower
    {"env.grid": 30, "env.bees": 30, "env.flowers": 900, "env.horizon": 1000,
     "env.max_tasks": 900, "env.max_orphans": 900},
    {"env.grid": 50, "env.bees": 50, "env.flowers": 1000, "env.horizon": 1000,
     "env.max_tasks": 1000, "env.max_orphans": 1000},
    {"env.grid": 1000, "env.bees": 1000, "env.flowers": 100000, "env.horizon": 1000000},
    {"env.flowers": 10},   # fewer flowers than the 24 task slots is still a valid world
])
def test_the_papers_larger_worlds_pass(overrides):
    assert load_config(None, overrides).env.grid == overrides.get("env.grid", 12)


def test_the_size_estimate_covers_the_worlds_arrays():
    """world_bytes is counted by hand from bee_sim.core.world (the config may not import the
    core): it must not fall below what a built World and its observation hold."""
    import numpy as np

    from bee_sim.core import World, generate

    def held(obj):
        names = ([f.name for f in dataclasses.fields(obj)] if dataclasses.is_dataclass(obj)
                 else list(vars(obj)))
        values = (getattr(obj, name) for name in names)
        return sum(v.nbytes for v in values if isinstance(v, np.ndarray))

    for overrides in ({}, {"env.grid": 30, "env.bees": 30, "env.flowers": 900,
                           "env.max_tasks": 900, "env.max_orphans": 900}):
        cfg = load_config(None, overrides)
        world = World(cfg, [generate(cfg, 1)])
        actual = held(world) + held(world.obs)
        estimate = sum(world_bytes(cfg.env).values())
        assert actual <= estimate <= 2 * actual, (overrides, actual, estimate)
    assert WORLD_BYTES_CAP == 256 << 20


def _laughs(levels=9, fan=10, under="flowers:\n  priorities: "):
    """'Billion laughs': each anchor holds `fan` aliases of the one before (10**9 leaves)."""
    value = "&a0 [" + ", ".join(["0.5"] * fan) + "]"
    for i in range(1, levels):
        value = f"&a{i} [{value}, " + ", ".join([f"*a{i - 1}"] * (fan - 1)) + "]"
    return under + value + "\n"


@pytest.mark.parametrize("under, key, line", [
    ("flowers:\n  priorities: ", "flowers.priorities", 3),   # under a known key
    ("laughs: ", "laughs", 2),                                # under an unknown one
])
def test_a_yaml_bomb_is_refused_at_once(tmp_path, under, key, line):
    path = tmp_path / "bomb.yaml"
    path.write_text(f"extends: {config_dir() / 'default.yaml'}\n" + _laughs(under=under))
    message, elapsed = _refused(load_config, path)
    assert message == (f"{path}: {key}: YAML anchors and aliases are not supported "
                       f"(line {line})")
    assert elapsed < 1.0


def test_a_yaml_bomb_in_an_extended_file_or_an_override_is_refused(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text(_laughs())
    (tmp_path / "top.yaml").write_text("extends: base.yaml\n")
    message, elapsed = _refused(load_config, tmp_path / "top.yaml")
    assert message.startswith(f"{base}: flowers.priorities: YAML anchors") and elapsed < 1
    message, elapsed = _refused(load_config, None, ["flowers.priorities=[&a [0.5], *a]"])
    assert message == ("--set: flowers.priorities[0]: YAML anchors and aliases are not "
                       "supported (line 1)") and elapsed < 1


def test_a_shared_structure_built_in_python_is_quoted_briefly():
    """A bomb that reaches from_dict another way (a record, a message) still fails at once:
    an error message quotes a value only as far as it shows."""
    value = [0.5] * 10
    for _ in range(8):
        value = [value] * 10
    tree = load_config().to_dict()
    tree["flowers"]["priorities"] = value
    message, elapsed = _refused(from_dict, tree, "rec")
    assert message.startswith("rec: flowers.priorities[0]: expected a number, got [[[")
    assert elapsed < 1.0


@pytest.mark.parametrize("text, expected", [
    ("env:\n  grid: [" + ", ".join(["1"] * 20000) + "]\n",
     "env.grid[9993]: more than 10000 YAML nodes"),
    ("env:\n  grid: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than 32 levels"),
    ("env:\n  grid: " + "9" * 5000 + "\n", "line 3: not valid YAML (Exceeds the limit"),
])
def test_a_huge_or_deep_yaml_is_refused_at_once(tmp_path, text, expected):
    path = tmp_path / "big.yaml"
    path.write_text(f"extends: {config_dir() / 'default.yaml'}\n{text}")
    message, elapsed = _refused(load_config, path)
    assert expected in message and elapsed < 1.0


def test_an_oversized_file_is_refused_unread(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text(f"extends: {config_dir() / 'default.yaml'}\n# " + "x" * MAX_FILE_BYTES)
    message, elapsed = _refused(load_config, path)
    assert message.startswith(f"{path}: the file is {path.stat().st_size:,} bytes, over the "
                              f"cap of {MAX_FILE_BYTES:,}") and elapsed < 0.1


def test_extends_must_name_a_short_chain_of_regular_files(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    message, _ = _refused(load_config, tmp_path / "a.yaml")
    assert message == f"{tmp_path / 'a.yaml'}: extends: loops back to itself"
    for i in range(MAX_EXTENDS + 1):
        (tmp_path / f"c{i}.yaml").write_text(f"extends: c{i + 1}.yaml\n")
    (tmp_path / f"c{MAX_EXTENDS + 1}.yaml").write_text("env: {}\n")
    message, _ = _refused(load_config, tmp_path / "c0.yaml")
    assert f"extends: a chain of more than {MAX_EXTENDS} files" in message
    (tmp_path / "z.yaml").write_text("extends: /dev/zero\n")
    message, elapsed = _refused(load_config, tmp_path / "z.yaml")
    assert message == "/dev/zero: cannot read: not a regular file" and elapsed < 0.1


def test_the_command_line_prints_a_too_big_world_in_one_line():
    proc = subprocess.run([sys.executable, "-m", "bee_sim.cli", "episode", "--config", "tiny",
                           "--set", "env.max_tasks=100000"],
                          capture_output=True, text=True, check=False, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("bee-sim: error: --set: env.max_tasks: ")
