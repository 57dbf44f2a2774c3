"""Typed, validated YAML: the machinery behind every config file of the project.

A schema is a frozen dataclass whose fields say their type (int, float, bool, str, tuples of
those, or another schema) and, through `spec`, their range or choices. `build` turns a nested
mapping into that dataclass or raises a one-line `ConfigError` naming the source and the
dotted key, so a command can print it and exit instead of showing a traceback. A schema may
define `check(source)` for rules that tie two of its keys together.

The world's config (bee_sim.config), the learners' (bee_agents.config, bee_retask.config) and
the study's experiment file (bee_sim.study.spec) are all read with it, so they fail alike.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable, Mapping
from dataclasses import field
from pathlib import Path
from typing import Any, TypeVar, dataclass_transform

import yaml

__all__ = [
    "ConfigError",
    "build",
    "merge",
    "override_pairs",
    "parse_override",
    "read_tree",
    "schema",
    "set_dotted",
    "show",
    "spec",
    "to_tree",
]


class ConfigError(ValueError):
    """A config problem, phrased as one line: `<file>: <key>: <what is wrong>`."""


def spec(lo: float | None = None, hi: float | None = None, choices: tuple[Any, ...] = (), *,
         lo_open: bool = False) -> Any:
    """A schema field with its admissible range (`lo`..`hi`, `lo` excluded if `lo_open`) or
    its admissible `choices`."""
    return field(metadata={"lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open})


_T = TypeVar("_T")


@dataclass_transform(frozen_default=True, field_specifiers=(spec, field))
def schema(cls: type[_T]) -> type[_T]:
    """A frozen dataclass whose fields `build` validates (type checkers see it as one)."""
    return dataclasses.dataclass(frozen=True)(cls)


# ---------------------------------------------------------------------------- validation

def build(cls: type, tree: Any, source: str, prefix: str = "",
          skip: tuple[str, ...] = ()) -> Any:
    """`cls` built from `tree`, every key checked; fields named in `skip` are left to their
    defaults. Raises ConfigError naming `source` and the dotted key."""
    if not isinstance(tree, Mapping):
        raise ConfigError(f"{source}: {prefix.rstrip('.') or '<top>'}: expected a mapping, "
                          f"got {show(tree)}")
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
            values[f.name] = build(typing.cast("type", hint), tree[f.name], source, key + ".")
        else:
            values[f.name] = _check_value(tree[f.name], hint, f.metadata, key, source)
    obj = cls(**values)
    check = getattr(obj, "check", None)
    if callable(check):
        check(source)
    return obj


def to_tree(obj: Any, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """The plain nested dict (lists, not tuples) that `build` makes `obj` from."""
    out = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.name not in skip}
    return {k: _plain(v) for k, v in out.items()}


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_tree(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _check_value(value: Any, hint: Any, meta: Mapping[str, Any], key: str, source: str) -> Any:
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{source}: {key}: expected a list, got {show(value)}")
        variadic = len(args) == 2 and args[1] is Ellipsis
        if not variadic and len(value) != len(args):
            raise ConfigError(f"{source}: {key}: expected a list of {len(args)}, got {len(value)}")
        if variadic and not value:
            raise ConfigError(f"{source}: {key}: expected a non-empty list")
        items = tuple(_check_scalar(v, args[0], meta, f"{key}[{i}]", source)
                      for i, v in enumerate(value))
        if not variadic and len(items) == 2 and items[0] > items[1]:
            raise ConfigError(f"{source}: {key}: expected [low, high] with low <= high, "
                              f"got {list(items)}")
        return items
    return _check_scalar(value, hint, meta, key, source)


def _check_scalar(value: Any, kind: Any, meta: Mapping[str, Any], key: str, source: str) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{source}: {key}: expected true or false, got {show(value)}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{source}: {key}: expected an integer, got {show(value)}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{source}: {key}: expected a number, got {show(value)}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(f"{source}: {key}: expected a finite number, got {value}")
    elif kind is str and not isinstance(value, str):
        raise ConfigError(f"{source}: {key}: expected a string, got {show(value)}")
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices", ())
    if choices and value not in choices:
        raise ConfigError(f"{source}: {key}: expected one of {', '.join(map(str, choices))}, "
                          f"got {show(value)}")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        op = ">" if meta.get("lo_open") else ">="
        raise ConfigError(f"{source}: {key}: expected a value {op} {lo}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(f"{source}: {key}: expected a value <= {hi}, got {value}")
    return value


def show(value: Any) -> str:
    """A value as an error message quotes it: its repr, cut to 40 characters."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


# ---------------------------------------------------------------------------- reading

def read_tree(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A YAML mapping from `path`, with the file it `extends:` merged under it."""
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
        raise ConfigError(f"{path}: <top>: expected a mapping, got {show(tree)}")
    base = tree.pop("extends", None)
    if base is None:
        return tree
    if not isinstance(base, str):
        raise ConfigError(f"{path}: extends: expected a file name, got {show(base)}")
    return merge(read_tree(path.parent / base, (*seen, path)), tree)


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """`base` with `over` laid on it, section by section."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def set_dotted(tree: dict[str, Any], key: str, value: Any, source: str) -> None:
    """tree["a"]["b"] = value for key "a.b"; the key must already exist."""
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


def override_pairs(overrides: Iterable[str] | Mapping[str, Any]) -> list[tuple[str, Any]]:
    """`--set` texts or a {dotted key: value} mapping, as (key, value) pairs."""
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    return [parse_override(text) for text in overrides]
