"""Config files: every preset loads; every mistake is one line naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from bee_sim.config import (
    LEGACY_SECTIONS,
    ConfigError,
    config_dir,
    from_dict,
    from_record,
    load_config,
)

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
