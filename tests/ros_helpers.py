"""Running the service as a user does: real processes, a ROS domain of the test's own."""

from __future__ import annotations

import fcntl
import itertools
import json
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

_ids = itertools.count()
_held: list = []  # the lock files of this process's last few domains
HELD_DOMAINS = 4  # a test uses one or two; the ones before it are done with


def _reserve_domain() -> int:
    """A domain in 1-101 that no other process running these tests holds: each domain has a
    lock file (flock), taken in an order that starts from this process's pid and held while
    this process may still use it. Test runs side by side then never share a domain: drawn
    from the pid alone, each pick would match each other run's current one once in 101."""
    start = os.getpid() * 7 + next(_ids)
    for k in range(101):
        domain = 1 + (start + k) % 101
        lock = open(f"/tmp/bee_sim_test_domain_{domain}.lock", "a")  # noqa: SIM115
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        _held.append(lock)
        if len(_held) > HELD_DOMAINS:
            _held.pop(0).close()
        return domain
    raise RuntimeError("every ROS domain 1-101 is held by other test runs on this machine")


def ros_env(**extra: str) -> dict[str, str]:
    """The environment with a ROS_DOMAIN_ID no other test (or test run) is using.

    Domains 1-101 only: a higher one puts the participants' UDP ports (7400 + 250 x domain
    and up) in Linux's ephemeral range (32768-60999), where any socket on the machine may hold
    one first (the ROS 2 docs, "The ROS_DOMAIN_ID").

    UDP alone (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), as the service's own processes choose for
    themselves (bee_sim.ros.discovery.fast_dds_defaults), unless `extra` says otherwise: so a
    process a test starts with plain rclpy, and then kills or ends with os._exit, leaves no Fast
    DDS files in /dev/shm either, and there is nothing to clean up (deleting shared-memory files
    by pattern would break other live runs on this machine).
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(_reserve_domain()), PYTHONUNBUFFERED="1",
               FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    env.update(extra)
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def world_cmd(*args: str) -> list[str]:
    return ["ros2", "run", "bee_sim", "world", *args]


def run_world(tmp: Path, *args: str, env=None, timeout: float = 120) -> tuple[dict, str]:
    """Run a whole episode; returns (the --summary-json content, stderr)."""
    summary = tmp / "summary.json"
    proc = subprocess.run(world_cmd("--summary-json", str(summary), *args), env=env or ros_env(),
                          capture_output=True, text=True, timeout=timeout, check=False)
    assert proc.returncode == 0, f"world exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return json.loads(summary.read_text()), proc.stderr


def children_of(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True,
                         check=False)
    return [int(x) for x in out.stdout.split()]


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def shm_ports(pid: int) -> list[str]:
    """The Fast DDS shared-memory ports a process has mapped (none over UDP alone)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return []
    return sorted(set(re.findall(r"fastrtps_port\d+", maps)))


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    state = stat.read_text().split()[2] if stat.exists() else "X"
    return state not in ("Z", "X")


def wait_for_line(proc: subprocess.Popen, needle: str, timeout: float) -> list[str]:
    """Wait until the process's stderr has a line containing `needle`; returns the lines so far.

    A thread per process reads stderr, so the pipe never fills and nothing blocks the test.
    """
    reader = _readers.get(proc.pid)
    if reader is None:
        reader = _readers[proc.pid] = _LineReader(proc)
    deadline = time.monotonic() + timeout
    with reader.cond:
        while not any(needle in line for line in reader.lines):
            left = deadline - time.monotonic()
            if left <= 0 or (reader.done and not any(needle in x for x in reader.lines)):
                raise AssertionError(f"no line with {needle!r} within {timeout} s; got:\n"
                                     + "\n".join(reader.lines[-40:]))
            reader.cond.wait(min(left, 0.1))
        return list(reader.lines)


class _LineReader:
    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self.done = False
        self.cond = threading.Condition()
        threading.Thread(target=self._read, args=(proc.stderr,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()
        with self.cond:
            self.done = True
            self.cond.notify_all()


_readers: dict[int, _LineReader] = {}


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
