"""How the run's processes find each other: over UDP unless told otherwise (docs/ros.md,
"Transport"), and a world that hosts its run's discovery server with the clients that find it
(docs/ros.md, "Discovery")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from ros_helpers import ros_env, stop, world_cmd

from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
from bee_sim.ros.discovery import (
    ANNOUNCE_PROFILE,
    DiscoveryServer,
    domain_warning,
    fast_dds_defaults,
)


def _port(env: dict[str, str]) -> int:
    """A port of the test's own, above the ephemeral range and every domain's DDS ports."""
    return 61000 + int(env["ROS_DOMAIN_ID"])


# ---------------------------------------------------------------------- the pieces

def test_the_defaults_are_udp_and_the_announcement_profile_unless_the_user_chose():
    ours = str(ANNOUNCE_PROFILE)
    env = {"PATH": "/bin"}
    assert fast_dds_defaults(env) == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                                      "FASTRTPS_DEFAULT_PROFILES_FILE": ours}
    assert env == {"PATH": "/bin", "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
                   "FASTRTPS_DEFAULT_PROFILES_FILE": ours}
    assert fast_dds_defaults(env) == {}, "a second call (a child process) changes nothing"
    for chosen, sets in (
            ({"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}, {"FASTRTPS_DEFAULT_PROFILES_FILE": ours}),
            ({"ROS_DISCOVERY_SERVER": "127.0.0.1:11811"}, {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}),
            ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}, {}),
            ({"FASTDDS_DEFAULT_PROFILES_FILE": "/mine.xml"}, {})):
        env = dict(chosen)
        assert fast_dds_defaults(env) == sets and env == {**chosen, **sets}, chosen
    env = {}
    assert fast_dds_defaults(env, announce=False) == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def test_the_announcement_profile_is_a_default_participant_profile():
    """Fast DDS ignores a profile file it cannot parse, with only a log line: check its shape."""
    root = ET.parse(ANNOUNCE_PROFILE).getroot()
    ns = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    participant = root.find("p:participant", ns)
    assert participant is not None and participant.get("is_default_profile") == "true"
    found = participant.find("p:rtps/p:builtin/p:discovery_config", ns)
    assert found is not None, "the settings must be under rtps/builtin/discovery_config"
    assert found.findtext("p:leaseAnnouncement/p:sec", namespaces=ns) == "1"
    assert found.findtext("p:initialAnnouncements/p:count", namespaces=ns) == "10"
    node = subprocess.run(
        [sys.executable, "-c", "import rclpy; rclpy.init(); rclpy.create_node('announce_check')"],
        env=ros_env(FASTRTPS_DEFAULT_PROFILES_FILE=str(ANNOUNCE_PROFILE)),
        capture_output=True, text=True, timeout=60, check=False)
    assert node.returncode == 0 and "XMLPARSER" not in node.stderr, \
        f"Fast DDS did not take the profile:\n{node.stderr[-2000:]}"


def test_the_server_address_parses_or_says_what_is_wrong():
    assert DiscoveryServer.parse("11811") == DiscoveryServer("127.0.0.1", 11811)
    assert DiscoveryServer.parse("10.0.0.2:7000").address == "10.0.0.2:7000"
    for bad, says in (("host:7000", "IPV4:PORT"), ("1.2.3:7000", "IPV4:PORT"),
                      ("1.2.3.4:70000", "not a UDP port"), ("x", "not a UDP port")):
        with pytest.raises(ValueError, match=says):
            DiscoveryServer.parse(bad)


def test_the_profile_makes_a_server_the_plain_variable_finds():
    xml = DiscoveryServer("127.0.0.1", 61234).profile()
    assert "<discoveryProtocol>SERVER</discoveryProtocol>" in xml
    assert "<prefix>44.53.00.5f.45.50.52.4f.53.49.4d.41</prefix>" in xml  # entry 0's prefix
    assert "<address>127.0.0.1</address><port>61234</port>" in xml
    env = DiscoveryServer("127.0.0.1", 61234).client_env(
        {"FASTRTPS_DEFAULT_PROFILES_FILE": "/x.xml", "PATH": "/bin"})
    assert env == {"ROS_DISCOVERY_SERVER": "127.0.0.1:61234", "PATH": "/bin"}


def test_hosting_refuses_what_would_make_it_something_else(monkeypatch):
    server = DiscoveryServer()
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    with pytest.raises(ValueError, match="needs Fast DDS"):
        server.host_here()
    monkeypatch.delenv("RMW_IMPLEMENTATION")
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/mine.xml")
    with pytest.raises(ValueError, match="unset FASTRTPS_DEFAULT_PROFILES_FILE"):
        server.host_here()
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE")
    profile = server.host_here()
    try:
        assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile)
        assert "SERVER" in profile.read_text()
    finally:
        profile.unlink()


def test_a_domain_in_the_ephemeral_ports_is_warned_of():
    assert domain_warning({"ROS_DOMAIN_ID": "101"}) is None
    assert domain_warning({}) is None
    assert "ephemeral range" in domain_warning({"ROS_DOMAIN_ID": "150"})


def test_a_bad_server_address_is_a_usage_error():
    out = subprocess.run(world_cmd("--discovery-server", "nowhere:1"), env=ros_env(),
                         capture_output=True, text=True, timeout=30, check=False)
    assert out.returncode == 2 and "expected PORT or IPV4:PORT" in out.stderr


# ---------------------------------------------------------------------- over ROS 2

def test_a_world_that_hosts_the_server_plays_the_in_process_episode(tmp_path):
    env = ros_env()
    port = _port(env)
    summary = tmp_path / "summary.json"
    out = subprocess.run(world_cmd("--config", "tiny", "--seed", "3", "--horizon", "60",
                                   "--no-record", "--discovery-server", str(port),
                                   "--summary-json", str(summary)),
                         env=env, capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert f"ROS_DISCOVERY_SERVER=127.0.0.1:{port}" in out.stderr
    result = json.loads(summary.read_text())
    cfg = load_config("tiny", ["env.horizon=60"])
    expected = run_episode(cfg, make_policy("greedy", cfg, 3), seed=3)
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()


def _by_hand(tmp_path, env: dict[str, str], clients: dict[str, str], timeout: str):
    """A --no-spawn world hosting the server; its retask node and agents started by hand with
    `clients` added to their environment. Returns the world's exit code and stderr."""
    keys = tmp_path / "keys"
    world = subprocess.Popen(world_cmd(
        "--no-spawn", "--config", "tiny", "--seed", "3", "--horizon", "40", "--no-record",
        "--quiet", "--key-dir", str(keys), "--startup-timeout", timeout,
        "--discovery-server", str(_port(env))), env=env, stderr=subprocess.PIPE, text=True)
    procs = []
    try:
        deadline = time.monotonic() + 30
        while not (keys / "retask.key").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        hand = dict(env, **clients)
        procs.append(subprocess.Popen(["ros2", "run", "bee_sim", "retask", "--key-file",
                                       str(keys / "retask.key")], env=hand,
                                      stderr=subprocess.DEVNULL))
        procs += [subprocess.Popen(["ros2", "run", "bee_sim", "agent", "--key-file",
                                    str(keys / f"bee_{bee}.key")], env=hand,
                                   stderr=subprocess.DEVNULL) for bee in range(4)]
        _, stderr = world.communicate(timeout=90)
        return world.returncode, stderr
    finally:
        for p in [world, *procs]:
            stop(p)


def test_processes_started_by_hand_join_with_the_variable_and_only_with_it(tmp_path):
    env = ros_env()
    address = f"127.0.0.1:{_port(env)}"
    code, stderr = _by_hand(tmp_path, env, {"ROS_DISCOVERY_SERVER": address}, "40")
    assert code == 0, stderr[-3000:]

    # the same processes, plain: the server takes no part in multicast discovery
    env = ros_env()
    code, stderr = _by_hand(tmp_path / "plain", env, {}, "8")
    assert code == 1, stderr[-3000:]
    assert "no hello from agents [0, 1, 2, 3] and the retask node" in stderr
    assert f"with ROS_DISCOVERY_SERVER=127.0.0.1:{_port(env)}?)" in stderr  # what to check
