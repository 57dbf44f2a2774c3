"""Typed, validated YAML: the machinery behind every config file of the project.

A schema is a frozen dataclass whose fields say their type (int, float, bool, str, tuples of
those, or another schema) and, through `spec`, their range or choices. `build` turns a nested
mapping into that dataclass or raises a one-line `ConfigError` naming the source and the
dotted key, so a command can print it and exit instead of showing a traceback. A schema may
define `check(source)` for rules that tie two of its keys together.

The world's config (bee_sim.config), the learners' (bee_agents.config, bee_retask.config) and
the study's experiment file (bee_sim.study.spec) are all read with it, so they fail alike.

Reading is bounded before anything is built: a file over `MAX_FILE_BYTES`, a YAML anchor or
alias (a few lines of nested aliases expand to a billion nodes: "billion laughs"), more than
`MAX_NODES` nodes, nesting deeper than `MAX_DEPTH` or an `extends:` chain longer than
`MAX_EXTENDS` files is refused at once, in one line, like any other mistake.
"""

from __future__ import annotations

import dataclasses
import re
import reprlib
import stat
import typing
from collections.abc import Iterable, Mapping
from dataclasses import field
from pathlib import Path
from typing import Any, TypeVar, dataclass_transform

import yaml

__all__ = [
    "MAX_DEPTH",
    "MAX_EXTENDS",
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "ConfigError",
    "build",
    "load_yaml",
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


class _Brief(reprlib.Repr):
    """reprlib's bounded repr, with a mapping's keys in their order (not sorted)."""

    def repr_dict(self, x: dict[Any, Any], level: int) -> str:
        if not x:
            return "{}"
        if level <= 0:
            return "{...}"
        items = [f"{self.repr1(k, level - 1)}: {self.repr1(v, level - 1)}"
                 for k, v in list(x.items())[:self.maxdict]]
        return "{" + ", ".join(items) + (", ..." if len(x) > self.maxdict else "") + "}"


_BRIEF = _Brief()
_BRIEF.maxlevel = 3
_BRIEF.maxstring = _BRIEF.maxlong = _BRIEF.maxother = 200   # show() cuts to 40 anyway


def _clip(text: str, room: int = 60) -> str:
    """`text` on one line, cut to `room` characters."""
    text = " ".join(text.split())
    return text if len(text) <= room else text[:room - 3] + "..."


def show(value: Any) -> str:
    """A value as an error message quotes it: its repr, cut to 40 characters. A container is
    written only as far as that shows (reprlib), so a huge or deeply shared one is quick."""
    try:
        text = _BRIEF.repr(value)
    except ValueError:   # an int past Python's digit limit
        text = f"<an integer of {value.bit_length()} bits>" if isinstance(value, int) else "?"
    return text if len(text) <= 40 else text[:37] + "..."


# ---------------------------------------------------------------------------- reading

MAX_FILE_BYTES = 1 << 20   # a config file is a few KiB; a bigger one is refused unread
MAX_NODES = 10_000         # YAML nodes in one file or value (config/default.yaml has 125)
MAX_DEPTH = 32             # nesting levels (a config nests three or four)
MAX_EXTENDS = 16           # files in one `extends:` chain (the presets use two)


class _Loader(yaml.SafeLoader):
    """yaml.SafeLoader that composes at most MAX_NODES nodes, MAX_DEPTH deep, and no anchor
    or alias: each is refused as its node is met, before anything is built, as a ConfigError
    naming the source, the dotted key and the line."""

    def __init__(self, text: str, source: str, prefix: str) -> None:
        super().__init__(text)
        self.source, self.key = source, prefix   # (not `prefix`: the Reader has one)
        self.path: list[str] = [prefix] if prefix else []
        self.nodes = 0

    def refuse(self, event: yaml.Event, what: str) -> ConfigError:
        key = _clip("".join(p if p.startswith("[") or i == 0 else "." + p
                            for i, p in enumerate(self.path)) or "<top>")
        mark = event.start_mark
        return ConfigError(f"{self.source}: {key}: {what}"
                           + (f" (line {mark.line + 1})" if mark is not None else ""))

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if isinstance(index, int):                 # an item of a sequence
            part: str | None = f"[{index}]"
        elif isinstance(index, yaml.ScalarNode):   # the value of a mapping's key
            part = str(index.value)
        elif index is not None:                    # the value of a complex key
            part = "?"
        else:                                      # a mapping's key, or the document
            part = None
        if part is not None:
            self.path.append(part)
        try:
            event = self.peek_event()  # type: ignore[no-untyped-call]  # (untyped in the stubs)
            if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
                raise self.refuse(event, "YAML anchors and aliases are not supported")
            self.nodes += 1
            if self.nodes > MAX_NODES:
                raise self.refuse(event, f"more than {MAX_NODES} YAML nodes (a config holds "
                                         f"a few hundred)")
            if len(self.path) > MAX_DEPTH:
                raise self.refuse(event, f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            if part is not None:
                self.path.pop()

    def construct_object(self, node: yaml.Node, deep: bool = False) -> Any:
        try:
            return super().construct_object(node, deep)
        except ConfigError:
            raise
        except (ValueError, OverflowError) as exc:   # a date out of range, a 5000-digit int
            where = f"{self.source}: {self.key}:" if self.key else f"{self.source}:"
            raise ConfigError(f"{where} line {node.start_mark.line + 1}: not valid YAML "
                              f"({_clip(str(exc))})") from None


# YAML 1.1 reads `1e-4` (no dot) as a string; YAML 1.2, and anyone typing `--set
# hdrl.finetune.lr=1e-4`, means the number
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def load_yaml(text: str, source: str, prefix: str = "") -> Any:
    """The YAML value in `text`, read with the bounds above; any problem is a one-line
    ConfigError `<source>: <key>: ...` (`prefix` is the dotted key `text` is the value of)."""
    where = f"{source}: {prefix}:" if prefix else f"{source}:"
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(f"{where} over {MAX_FILE_BYTES >> 20} MiB of YAML (a config is a "
                          f"few KiB)")
    loader = _Loader(text, source, prefix)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}" if mark else "?"
        raise ConfigError(f"{where} {line}: not valid YAML") from None
    finally:
        loader.dispose()


def _read_text(path: Path) -> str:
    """The text of a regular file of at most MAX_FILE_BYTES, checked before it is read."""
    try:
        info = path.stat()
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(f"{path}: cannot read: not a regular file")
        size = info.st_size
        if size <= MAX_FILE_BYTES:
            with path.open("rb") as f:
                data = f.read(MAX_FILE_BYTES + 1)   # the file may have grown since stat
            size = len(data)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if size > MAX_FILE_BYTES:
        raise ConfigError(f"{path}: the file is {size:,} bytes, over the cap of "
                          f"{MAX_FILE_BYTES:,} (a config is a few KiB)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: byte {exc.start}: not UTF-8 text") from None


def read_tree(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """A YAML mapping from `path`, with the file it `extends:` merged under it."""
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: extends: loops back to itself")
    if len(seen) >= MAX_EXTENDS:
        raise ConfigError(f"{seen[-1]}: extends: a chain of more than {MAX_EXTENDS} files")
    tree = load_yaml(_read_text(path), str(path))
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
        raise ConfigError(f"--set {_clip(text)}: expected key=value, e.g. --set env.grid=20")
    key = key.strip()
    return key, load_yaml(raw, "--set", key)


def override_pairs(overrides: Iterable[str] | Mapping[str, Any]) -> list[tuple[str, Any]]:
    """`--set` texts or a {dotted key: value} mapping, as (key, value) pairs."""
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    return [parse_override(text) for text in overrides]
