"""The agent and retask processes a world starts (`ros2 run bee_sim agent --bee i`, or
`agents --bees 0-3` for several bees in one process, and `retask`), and their reaping on every
way out: success, Ctrl-C, SIGTERM and error."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

from .auth import Credentials, pipe_with


class Children:
    """The processes this world started; `reap()` stops them (SIGTERM, then SIGKILL)."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.env = env  # None: this process's own
        self.procs: list[subprocess.Popen] = []
        self.agents: dict[int, subprocess.Popen] = {}
        self._started_as: dict[subprocess.Popen, tuple] = {}  # for `restart`

    def spawn(self, executable: str, *args: str, credentials: Credentials | list[Credentials],
              ros_args: list[str] | None = None,
              bees: list[int] | None = None) -> subprocess.Popen:
        """`ros2 run bee_sim <executable> <args>`, a process of the run (playing `bees`); its
        credentials reach it through an inherited pipe (`--key-fd`), which no other process
        can read."""
        argv = ros2_run(executable, *args, ros_args=ros_args)  # before the pipe: may raise
        fd = pipe_with(credentials)
        try:
            at = len(argv) - (len(ros_args) + 1 if ros_args else 0)
            argv[at:at] = ["--key-fd", str(fd)]
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, pass_fds=(fd,), env=self.env)
        finally:
            os.close(fd)
        self.procs.append(proc)
        self._started_as[proc] = (executable, args, credentials, ros_args, bees)
        for bee in bees or ():
            self.agents[bee] = proc
        return proc

    def restart(self, proc: subprocess.Popen) -> subprocess.Popen:
        """Stop `proc` and start it again as it was started (its bees, its credentials): for a
        process that never joined the run. SIGCONT too: a stopped process acts on SIGTERM
        only once it runs again."""
        executable, args, credentials, ros_args, bees = self._started_as.pop(proc)
        self.procs.remove(proc)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            proc.send_signal(signal.SIGCONT)
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return self.spawn(executable, *args, credentials=credentials, ros_args=ros_args,
                          bees=bees)

    def exited(self, bee: int) -> bool:
        """Whether the agent process of this bee (started here) has exited: with several bees
        a process, a killed one takes exactly its own bees."""
        proc = self.agents.get(bee)
        return proc is not None and proc.poll() is not None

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


def ros2_run(executable: str, *args: str, ros_args: list[str] | None = None) -> list[str]:
    """The command line of `ros2 run bee_sim <executable> <args>`; `ros_args` (the world's
    own remaps and namespace) go after `--ros-args`, so the child joins the same names."""
    ros2 = shutil.which("ros2")
    if ros2 is None:
        raise FileNotFoundError("ros2 is not on PATH: source install/setup.bash first")
    tail = ["--ros-args", *ros_args] if ros_args else []
    return [ros2, "run", "bee_sim", executable, *args, *tail]
