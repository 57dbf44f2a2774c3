"""The floor plan: dependencies run one way, and each floor keeps its heavy parts to itself.

The import graph of every file of bee_sim, bee_agents and bee_retask is built from the source
(module-level imports and imports inside functions alike) and checked against the layers:

    bee_sim.schema -> bee_sim.config -> bee_sim.core -> the rest of the world library
    -> bee_retask -> bee_agents -> bee_sim.ros | bee_sim.study -> bee_sim.cli

A module may import its own layer or those below it, never one above; ros and the study stand
side by side and never import each other; no two files import each other, however far round.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bee_sim", "bee_agents", "bee_retask")

# (module prefix, layer), bottom first; a module takes the layer of its longest prefix
LAYERS = [
    ("bee_sim.schema", 0),
    ("bee_sim.config", 1),
    ("bee_sim.core", 2),
    ("bee_sim", 3),           # the world library: envs, reference policies, episode, render, MILP
    ("bee_retask", 4),        # the retasking net: the world library only
    ("bee_agents", 5),        # the learners: the retasking net and the world library
    ("bee_sim.ros", 6),       # the ROS 2 service
    ("bee_sim.study", 6),     # the evaluation study, beside the service
    ("bee_sim.cli", 7),       # the command line registers every layer's commands
]
PEERS = ("bee_sim.ros", "bee_sim.study")   # one floor, two rooms: neither imports the other

# Third-party packages a layer must not import (at module level or inside a function).
FORBIDDEN = {
    "bee_sim.schema": {"numpy", "rclpy", "torch", "pettingzoo", "gymnasium"},
    "bee_sim.config": {"rclpy", "torch", "pettingzoo", "gymnasium"},
    "bee_sim.core": {"rclpy", "torch", "pettingzoo", "gymnasium", "pulp", "scipy", "PIL",
                     "matplotlib", "mcap", "mcap_ros2", "yaml"},
    "bee_sim": {"rclpy", "torch", "mcap", "mcap_ros2"},      # the world library
    "bee_retask": {"rclpy", "mcap", "mcap_ros2", "pulp"},
    "bee_agents": {"rclpy", "mcap", "mcap_ros2", "pulp"},
    "bee_sim.study": {"rclpy", "mcap", "mcap_ros2"},
    "bee_sim.ros": set(),                                    # the one home of rclpy and MCAP
    "bee_sim.cli": {"rclpy", "torch"},                       # `bee-sim episode` loads neither
}

# The only imports of project modules inside functions, each for a reason that is not a cycle.
LAZY_ALLOWED = {
    # PEP 562: `bee_sim.parallel_env` without loading pettingzoo for `import bee_sim.core`
    ("bee_sim", "bee_sim.env"),
    # reading a recording needs rclpy, which `bee-sim episode` must not load
    ("bee_sim.cli", "bee_sim.ros.recorded_run"),
    # torch is an optional extra: `bee-sim` loads the trainers only for `bee-sim train`
    ("bee_agents.cli", "bee_agents.train"),
    # the ONNX-acted hdrl must not load torch; only a `.pt` checkpoint, named, acts with torch
    ("bee_agents.onnx_policy", "bee_agents.policy"),
}


@dataclass(frozen=True)
class Import:
    source: str       # the importing module
    target: str       # the project module it names (the most specific one)
    in_function: bool
    line: int

    def where(self) -> str:
        return f"{module_path(self.source)}:{self.line}"


@cache
def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def module_path(name: str) -> str:
    return str(modules()[name].relative_to(ROOT))


def resolve(name: str) -> str | None:
    """The project module `name` refers to: itself, or the module that defines it."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        candidate = ".".join(parts[:k])
        if candidate in modules():
            return candidate
    return None


def _raw_imports(module: str) -> list[tuple[str, bool, int]]:
    """(imported name, inside a function, line) for every import statement of `module`."""
    path = modules()[module]
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                      ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function, child.lineno) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    up = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(up + ([base] if base else []))
                out.append((base, in_function, child.lineno))
                out.extend((f"{base}.{a.name}", in_function, child.lineno) for a in child.names)
            visit(child, inner)

    visit(tree, False)
    return out


@cache
def project_imports() -> tuple[Import, ...]:
    found = []
    for module in modules():
        by_line: dict[tuple[int, bool], set[str]] = {}
        for name, in_function, line in _raw_imports(module):
            target = resolve(name)
            if target is not None and target != module:
                by_line.setdefault((line, in_function), set()).add(target)
        for (line, in_function), targets in by_line.items():
            # `from .core import World` names bee_sim.core; `from .core import world` names
            # bee_sim.core.world: keep the most specific module of each statement
            found.extend(Import(module, t, in_function, line) for t in targets
                         if not any(o != t and o.startswith(t + ".") for o in targets))
    return tuple(found)


def layer(module: str) -> tuple[int, str]:
    """(layer, the prefix that placed it)."""
    best = max((p for p, _ in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return dict(LAYERS)[best], best


def _room(module: str) -> str | None:
    return next((p for p in PEERS if module == p or module.startswith(p + ".")), None)


# ------------------------------------------------------------------------------ tests

def test_the_graph_is_built_from_every_file():
    names = set(modules())
    assert {"bee_sim.core.world", "bee_sim.ros.world_node", "bee_agents.ddqn",
            "bee_retask.net", "bee_sim.study.runner", "bee_sim.cli"} <= names
    # a sanity check of the parser itself: the world imports the rules it is made of
    assert any(i.source == "bee_sim.core.world" and i.target == "bee_sim.core.claims"
               for i in project_imports())


def test_no_module_imports_a_layer_above_its_own():
    upward = [f"{i.where()} imports {i.target} (layer {layer(i.target)[0]} "
              f"'{layer(i.target)[1]}' is above layer {layer(i.source)[0]} "
              f"'{layer(i.source)[1]}')"
              for i in project_imports() if layer(i.target)[0] > layer(i.source)[0]]
    assert not upward, "upward imports:\n" + "\n".join(upward)


def test_the_service_and_the_study_do_not_import_each_other():
    crossing = [f"{i.where()} imports {i.target}" for i in project_imports()
                if _room(i.source) and _room(i.target) and _room(i.source) != _room(i.target)]
    assert not crossing, ("bee_sim.ros and bee_sim.study stand side by side; what both need "
                          "belongs a floor below:\n" + "\n".join(crossing))


def test_no_file_imports_itself_round_a_cycle():
    graph: dict[str, set[str]] = {m: set() for m in modules()}
    for i in project_imports():
        graph[i.source].add(i.target)
    cycles = _strongly_connected(graph)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(sorted(c)) for c in cycles)


def test_imports_inside_functions_are_never_a_way_round_the_floor_plan():
    lazy = [f"{i.where()} imports {i.target} inside a function" for i in project_imports()
            if i.in_function and (i.source, i.target) not in LAZY_ALLOWED]
    assert not lazy, ("import project modules at the top of the file (a lazy import hides a "
                      "cycle or an upward dependency):\n" + "\n".join(lazy))


def test_each_layer_keeps_off_the_heavy_packages_that_are_not_its_own():
    bad = []
    for module in modules():
        rule = max((p for p in FORBIDDEN if module == p or module.startswith(p + ".")),
                   key=len, default=None)
        if rule is None:
            continue
        for name, _, line in _raw_imports(module):
            if name.split(".")[0] in FORBIDDEN[rule]:
                bad.append(f"{module_path(module)}:{line} imports {name}")
    assert not bad, "\n".join(sorted(set(bad)))


def _loaded_after(statements: str, watch: tuple[str, ...]) -> list[str]:
    """Which of `watch` a fresh interpreter has loaded after running `statements`."""
    code = (f"import sys; {statements}; "
            f"print(','.join(m for m in {watch!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return [m for m in out.stdout.strip().split(",") if m]


@pytest.mark.parametrize("module", ["bee_sim.core", "bee_sim.config", "bee_sim.policies",
                                    "bee_sim.episode", "bee_sim.vector_env"])
def test_the_world_library_loads_neither_rclpy_nor_torch(module):
    run_greedy = (f"import {module}; from bee_sim.policies import make_policy; "
                  "from bee_sim.config import load_config; make_policy('greedy', load_config())")
    assert _loaded_after(run_greedy, ("rclpy", "torch", "bee_agents", "bee_retask")) == []


def test_the_core_loads_no_env_api():
    assert _loaded_after("import bee_sim.core, bee_sim.config",
                         ("rclpy", "torch", "pettingzoo", "gymnasium")) == []


def test_a_cycle_and_an_upward_import_would_be_caught():
    """The checks above on a made-up graph: what they must find."""
    assert _strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [
        {"a", "b", "c"}]
    assert layer("bee_sim.core.world")[0] < layer("bee_sim.policies")[0] \
        < layer("bee_agents.policy")[0] < layer("bee_sim.ros.agent_node")[0]
    assert layer("bee_retask.net")[0] < layer("bee_agents.encoders")[0]
    assert _room("bee_sim.ros.world_node") != _room("bee_sim.study.cells")


def _strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    """The cycles of `graph`: its strongly connected parts of more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                part.add(w)
                if w == v:
                    break
            if len(part) > 1 or v in graph.get(v, ()):
                found.append(part)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found
