"""The layering rules: the core imports neither rclpy nor torch, and no layer imports upward."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# lower layers first; a module may import only its own layer or those before it
LAYERS = [
    ["bee_sim/config.py"],
    ["bee_sim/core"],
    ["bee_sim/render.py"],                       # draws core state; no rules of its own
    ["bee_sim/env.py", "bee_sim/vector_env.py"],
    ["bee_sim/policies.py", "bee_sim/episode.py", "bee_agents", "bee_retask",
     "bee_sim/milp"],                            # the MILP imports only config and core
    ["bee_sim/ros", "bee_sim/study"],            # the ROS 2 service; the evaluation study
    ["bee_sim/cli.py"],
]


def layer_of(module: str) -> int | None:
    path = module.replace(".", "/")
    for i, members in enumerate(LAYERS):
        for m in members:
            stem = m[:-3] if m.endswith(".py") else m
            if path == stem or path.startswith(stem + "/"):
                return i
    return None


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return found


def test_no_module_imports_a_layer_above_its_own():
    for i, members in enumerate(LAYERS):
        for m in members:
            target = ROOT / m
            files = [target] if target.is_file() else sorted(target.rglob("*.py"))
            for f in files:
                for name in imports_of(f):
                    j = layer_of(name)
                    assert j is None or j <= i, f"{f.relative_to(ROOT)} imports {name} (layer {j} > {i})"


def test_core_imports_neither_rclpy_nor_torch_nor_the_env_api():
    code = ("import sys, bee_sim.core, bee_sim.config; "
            "bad = [m for m in ('rclpy', 'torch', 'pettingzoo', 'gymnasium') if m in sys.modules]; "
            "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
