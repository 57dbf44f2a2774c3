"""The episode across network namespaces: the world on one "host", the agents on two others.

Three network namespaces stand in for three machines on one switch:

    <world ns>   a bridge (the switch) with 10.213.0.1; the world (--no-spawn) and retask run here
    <host B ns>  10.213.0.2 on a veth plugged into the bridge; agents 0 and 1
    <host C ns>  10.213.0.3 on a veth plugged into the bridge; agents 2 and 3

Every process runs with FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (shared memory does not cross
namespaces) and the default discovery range (SUBNET: multicast on the veth links), as on real
hosts. The namespaces are named after the pid, so concurrent runs do not collide, and a
finalizer always deletes them (and any process still inside), even when a test fails.

Needs root for `ip netns`. Without it the tests skip, except under CI (CI set), where they
fail: there they must run. docs/deploy.md points here as the proof that the service runs
across hosts.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import ros_env, world_cmd

from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy

PRESET, SEED, HORIZON = "tiny", 3, 60
AGENT_HOSTS = {"b": (0, 1), "c": (2, 3)}  # the tiny config has 4 bees
SUBNET = "10.213.0"
# what the processes inside need; `ip netns exec` keeps the caller's environment, and we
# also name these explicitly on the command line (`env K=V ...`) so nothing depends on that
PASSED = ("PATH", "AMENT_PREFIX_PATH", "PYTHONPATH", "LD_LIBRARY_PATH", "ROS_DOMAIN_ID",
          "FASTDDS_BUILTIN_TRANSPORTS", "PYTHONUNBUFFERED")


def sh(*argv: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(argv, check=False, capture_output=True, text=True, timeout=30)
    if check and proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}: {proc.stderr.strip()}")
    return proc


def unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"CI must run the namespace test, but {reason}")
    pytest.skip(reason)


class Net:
    """The namespaces, their links, and the processes started inside them."""

    def __init__(self):
        tag = str(os.getpid())
        self.world_ns = f"bee_sim_w{tag}"
        self.hosts = {h: f"bee_sim_{h}{tag}" for h in AGENT_HOSTS}
        self.bridge = f"bsbr{tag}"
        self.host_if = {h: f"bs{h}{tag}" for h in AGENT_HOSTS}       # inside the agent host
        self.port_if = {h: f"bs{h}p{tag}" for h in AGENT_HOSTS}      # its bridge port
        self.procs: list[subprocess.Popen] = []

    @property
    def all_ns(self) -> list[str]:
        return [self.world_ns, *self.hosts.values()]

    def up(self) -> None:
        w = self.world_ns
        for ns in self.all_ns:
            sh("ip", "netns", "add", ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        sh("ip", "-n", w, "link", "add", self.bridge, "type", "bridge")
        sh("ip", "-n", w, "addr", "add", f"{SUBNET}.1/24", "dev", self.bridge)
        sh("ip", "-n", w, "link", "set", self.bridge, "up")
        for k, (h, ns) in enumerate(self.hosts.items(), start=2):
            inner, port = self.host_if[h], self.port_if[h]
            sh("ip", "link", "add", inner, "type", "veth", "peer", "name", port)
            sh("ip", "link", "set", inner, "netns", ns)
            sh("ip", "link", "set", port, "netns", w)
            sh("ip", "-n", w, "link", "set", port, "master", self.bridge)
            sh("ip", "-n", w, "link", "set", port, "up")
            sh("ip", "-n", ns, "addr", "add", f"{SUBNET}.{k}/24", "dev", inner)
            sh("ip", "-n", ns, "link", "set", inner, "up")

    def set_hosts_link(self, state: str) -> None:
        for h, ns in self.hosts.items():
            sh("ip", "-n", ns, "link", "set", self.host_if[h], state)

    def packets(self, h: str) -> tuple[int, int]:
        """(rx, tx) packet counters of agent host h's veth."""
        stats = json.loads(sh("ip", "-n", self.hosts[h], "-s", "-j", "link", "show", "dev",
                              self.host_if[h]).stdout)[0]["stats64"]
        return stats["rx"]["packets"], stats["tx"]["packets"]

    def popen(self, ns: str, argv: list[str], env: dict, **kw) -> subprocess.Popen:
        named = [f"{k}={env[k]}" for k in PASSED if k in env]
        proc = subprocess.Popen(["ip", "netns", "exec", ns, "env", "-u", "ROS_LOCALHOST_ONLY",
                                 *named, *argv], env=env, stdin=subprocess.DEVNULL, **kw)
        self.procs.append(proc)
        return proc

    def stop_all(self) -> None:
        """Ctrl-C every process this test started; kill what has not left after 10 s."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        self.procs.clear()

    def down(self) -> None:
        """Stop whatever still runs inside, then delete the namespaces (and so the links).

        UDPv4-only processes make no Fast DDS files in /dev/shm, so there is nothing to clean
        there, and a blanket clean would break other runs' live shared-memory ports."""
        self.stop_all()
        for ns in self.all_ns:
            for pid in sh("ip", "netns", "pids", ns, check=False).stdout.split():
                # only processes of this test can be in these namespaces
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            sh("ip", "netns", "del", ns, check=False)


@pytest.fixture(scope="module")
def net():
    if shutil.which("ip") is None:
        unavailable("the `ip` command (iproute2) is not installed")
    if os.geteuid() != 0:
        unavailable("`ip netns` needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN)")
    net = Net()
    try:
        net.up()
    except RuntimeError as exc:
        net.down()
        unavailable(f"cannot make network namespaces here: {exc}")
    try:
        yield net
    finally:
        net.down()
        left = sh("ip", "netns", "list").stdout
        assert not any(ns in left for ns in net.all_ns), f"namespaces left behind:\n{left}"


def netns_env() -> dict[str, str]:
    env = ros_env()  # UDP alone (shared memory does not cross namespaces), no ROS_LOCALHOST_ONLY
    for key in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS",
                "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_DISCOVERY_SERVER"):
        env.pop(key, None)  # the defaults: multicast discovery on the subnet
    return env


def key_files(folder: Path, timeout: float = 30) -> Path:
    """The world's key folder once it is whole (the retask node's file is written last)."""
    deadline = time.monotonic() + timeout
    while not (folder / "retask.key").exists():
        assert time.monotonic() < deadline, f"the world wrote no key files in {folder}"
        time.sleep(0.1)
    return folder


def start_retask(net: Net, env: dict, keys: Path, *extra: str, stderr) -> subprocess.Popen:
    return net.popen(net.world_ns, ["ros2", "run", "bee_sim", "retask", "--key-file",
                                    str(key_files(keys) / "retask.key"), *extra], env,
                     stderr=stderr)


def start_agents(net: Net, env: dict, logs: Path, keys: Path,
                 *extra: str) -> list[subprocess.Popen]:
    """Each agent on its host, with its own key file (copied there by hand, in real life)."""
    procs = []
    for h, bees in AGENT_HOSTS.items():
        for i in bees:
            with open(logs / f"agent{i}.log", "w") as log:
                procs.append(net.popen(net.hosts[h], [
                    "ros2", "run", "bee_sim", "agent", "--key-file",
                    str(key_files(keys) / f"bee_{i}.key"), *extra], env, stderr=log))
    return procs


def tails(logs: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-800:]}" for p in sorted(logs.glob("*.log")))


def test_the_environment_reaches_inside_the_namespaces(net):
    env = netns_env()
    for ns in net.all_ns:
        out = net.popen(ns, ["env"], env, stdout=subprocess.PIPE, text=True).communicate()[0]
        inside = dict(line.split("=", 1) for line in out.splitlines() if "=" in line)
        for key in PASSED:
            assert inside.get(key) == env.get(key), f"{key} differs inside {ns}"
        assert "ROS_LOCALHOST_ONLY" not in inside


def test_episode_across_namespaces_equals_in_process(net, tmp_path):
    net.set_hosts_link("up")
    env = netns_env()
    summary = tmp_path / "summary.json"
    before = {h: net.packets(h) for h in AGENT_HOSTS}
    keys = tmp_path / "keys"
    world = net.popen(net.world_ns, world_cmd(
        "--no-spawn", "--config", PRESET, "--seed", str(SEED), "--horizon", str(HORIZON),
        "--no-record", "--quiet", "--startup-timeout", "30", "--summary-json", str(summary),
        "--key-dir", str(keys)), env, stderr=subprocess.PIPE, text=True)
    with open(tmp_path / "retask.log", "w") as log:
        start_retask(net, env, keys, stderr=log)
    agents = start_agents(net, env, tmp_path, keys)
    try:
        _, stderr = world.communicate(timeout=45)
    except subprocess.TimeoutExpired:
        world.kill()
        _, stderr = world.communicate()
        pytest.fail(f"the world did not finish in 45 s:\n{stderr[-3000:]}\n{tails(tmp_path)}")
    assert world.returncode == 0, (f"world exited {world.returncode}:\n{stderr[-3000:]}\n"
                                   f"{tails(tmp_path)}")
    result = json.loads(summary.read_text())
    assert not keys.exists(), "the run's key files outlived it"

    cfg = load_config(PRESET, [f"env.horizon={HORIZON}"])
    expected = run_episode(cfg, make_policy("greedy", cfg, SEED), seed=SEED)
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()
    assert result["late_actions"] == 0 and result["rejected_messages"] == 0
    assert expected.score.orphans_adopted > 0  # claims went agent host -> retask and back

    # every observation went out over an agent host's veth and every action came back on it
    for h, bees in AGENT_HOSTS.items():
        rx, tx = (a - b for a, b in zip(net.packets(h), before[h], strict=True))
        assert rx >= HORIZON * len(bees) and tx >= HORIZON * len(bees), (h, rx, tx)
    for proc in agents:  # agents leave by themselves once the world has gone
        assert proc.wait(timeout=15) == 0


def test_with_the_links_down_the_world_gets_no_agents(net, tmp_path):
    net.set_hosts_link("down")
    try:
        env = netns_env()
        keys = tmp_path / "keys"
        world = net.popen(net.world_ns, world_cmd(
            "--no-spawn", "--config", PRESET, "--seed", str(SEED), "--no-record", "--quiet",
            "--startup-timeout", "8", "--key-dir", str(keys)), env, stderr=subprocess.PIPE,
            text=True)
        start_retask(net, env, keys, "--startup-timeout", "15", stderr=subprocess.DEVNULL)
        agents = start_agents(net, env, tmp_path, keys, "--startup-timeout", "15")
        t0 = time.monotonic()
        _, stderr = world.communicate(timeout=30)
        assert world.returncode == 1, stderr[-3000:]
        # only the agents are missing: the retask node, on the world's host, was heard (and so
        # it heard no agent's claims either)
        assert ("no hello from agents [0, 1, 2, 3]; the retask node hears no claims from bees "
                "[0, 1, 2, 3] after 8 s") in stderr, stderr[-3000:]
        assert time.monotonic() - t0 < 20
        assert all(proc.poll() is None for proc in agents), "agents should still be waiting"
    finally:
        net.stop_all()
        net.set_hosts_link("up")
