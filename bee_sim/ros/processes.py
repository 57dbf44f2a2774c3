"""The agent and retask processes a world starts (`ros2 run bee_sim agent --bee i`, `retask`),
and their reaping on every way out: success, Ctrl-C, SIGTERM and error."""

from __future__ import annotations

import shutil
import signal
import subprocess
import time


class Children:
    """The processes this world started; `reap()` stops them (SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def spawn(self, argv: list[str]) -> None:
        self.procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL))

    def reap(self, grace: float = 5.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def ros2_run(executable: str, *args: str) -> list[str]:
    """The command line of `ros2 run bee_sim <executable> <args>`."""
    ros2 = shutil.which("ros2")
    if ros2 is None:
        raise FileNotFoundError("ros2 is not on PATH: source install/setup.bash first")
    return [ros2, "run", "bee_sim", executable, *args]
