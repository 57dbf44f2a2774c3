"""The ROS 2 service: world, agent and retask nodes, recording, replay, and `ros2 run`."""

import os
import sys
from pathlib import Path


def _wheel_prefix_on_ament_path() -> None:
    """The PyPI ROS 2 wheels install their packages' share/ (the ament index, the .msg files
    that recordings embed) under this Python's prefix. A ROS install's setup.bash puts its
    prefix on AMENT_PREFIX_PATH; `source install/setup.bash` alone does not name the wheels'
    one, so it is added here, for this process and the ones it starts."""
    prefix = sys.prefix
    if not Path(prefix, "share", "ament_index", "resource_index", "packages").is_dir():
        return
    paths = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if prefix not in paths:
        os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join([*paths, prefix])


_wheel_prefix_on_ament_path()
