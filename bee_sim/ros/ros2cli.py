"""`ros2 run <package> <executable> [args]` for workspaces built from the PyPI wheels.

There is no ros2cli on PyPI. This does what `ros2run` does: find the first prefix on
AMENT_PREFIX_PATH whose ament index lists the package, then run `<prefix>/lib/<pkg>/<exe>`.
It replaces itself with the executable, so signals reach the node directly. When a real
ros2cli is installed (a `ros2` elsewhere on PATH), every command is handed to it.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

USAGE = "usage: ros2 run <package> <executable> [args ...]"


def real_ros2() -> str | None:
    """Another `ros2` on PATH that is not this shim (a real ROS 2 install)."""
    me = Path(sys.argv[0]).resolve() if sys.argv and sys.argv[0] else None
    for folder in os.environ.get("PATH", "").split(os.pathsep):
        candidate = shutil.which("ros2", path=folder) if folder else None
        if candidate and Path(candidate).resolve() != me:
            try:
                head = Path(candidate).read_bytes()[:400]
            except OSError:
                continue
            if b"bee_sim.ros.ros2cli" not in head:
                return candidate
    return None


def find_executable(package: str, executable: str) -> Path:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if not prefixes:
        raise LookupError("AMENT_PREFIX_PATH is not set: source install/setup.bash first")
    for prefix in prefixes:
        marker = Path(prefix, "share", "ament_index", "resource_index", "packages", package)
        if not marker.is_file():
            continue
        lib = Path(prefix, "lib", package)
        path = lib / executable
        if path.is_file() and os.access(path, os.X_OK):
            return path
        found = sorted(p.name for p in lib.iterdir()) if lib.is_dir() else []
        raise LookupError(f"No executable found: '{executable}' in package '{package}' "
                          f"(it has: {', '.join(found) or 'none'})")
    raise LookupError(f"Package '{package}' not found")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    other = real_ros2()
    if other:
        os.execv(other, [other, *args])
    if (len(args) < 3 and args[:1] == ["run"]) or not args or args[0] in ("-h", "--help"):
        print(USAGE, file=sys.stderr)
        return 2
    if args[0] != "run":
        print(f"ros2: only 'run' is available without a ROS 2 install ({USAGE})", file=sys.stderr)
        return 2
    try:
        path = find_executable(args[1], args[2])
    except LookupError as exc:
        print(exc, file=sys.stderr)
        return 1
    os.execv(path, [str(path), *args[3:]])
    return 0  # not reached


if __name__ == "__main__":
    sys.exit(main())
