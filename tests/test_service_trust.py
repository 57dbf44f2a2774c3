"""A service that cannot be fooled: each attack of issue 11 done for real, by an outside rclpy
process in the run's ROS domain, beside a running world (docs/ros.md, "Threat model").

The attacker reads what anyone in the domain can (the run id and the step, from a bee's
observations) and sends what it likes: actions and claims in a bee's name, a claim of a million
flowers, observations from the future, bytes that are no message, a real observation's bytes
with a forged MAC. The score must be exactly the in-process one and every
forged message counted as rejected. Two worlds in one domain, and one in a namespace, each play
their own episode; a paused agent carries on or is lost by the rules; agents see only their
own bee.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

from ros_helpers import children_of, cmdline, ros_env, stop, wait_for_line, world_cmd

from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy

ATTACKER = r"""
import json, os, sys, time
import rclpy
from rclpy.node import Node
from bee_interfaces.msg import BeeAction, BeeObservation, OrphanClaim
from bee_sim.ros import topics

rclpy.init()
node = Node("attacker")
act, obs = topics.action(2), topics.observation(2)
pub_act = node.create_publisher(BeeAction, act.name, act.qos)
pub_claim = node.create_publisher(OrphanClaim, topics.CLAIMS.name, topics.CLAIMS.qos)
pub_obs = node.create_publisher(BeeObservation, obs.name, obs.qos)
FUTURE = 10 ** 9
seen = {"run": None, "step": 0}
forged = os.urandom(32)

def sniff(m):  # what anyone in the domain reads: the run id and the step
    if m.step < FUTURE and not m.ended:
        seen["run"], seen["step"] = m.run, int(m.step)
        if len(m.task_ids) and bytes(m.mac) != forged:
            seen["last"] = m  # a real observation, to send again with a forged MAC

node.create_subscription(BeeObservation, obs.name, sniff, obs.qos)
end = time.monotonic() + float(sys.argv[1])
graph, huge_sent = None, 0.0
while time.monotonic() < end:
    try:
        rclpy.spin_once(node, timeout_sec=0.005)
    except Exception:  # our own junk bytes, heard back, do not deserialize
        pass
    run, s = seen["run"], seen["step"]
    if run is None:
        continue
    if graph is None and s > 20:  # who subscribes to what, from the ROS graph
        try:
            graph = {f"bee_{i}": sorted(
                name for name, _ in node.get_subscriber_names_and_types_by_node(f"bee_{i}", "/"))
                for i in range(4)}
        except Exception:  # a node not discovered yet: ask again
            graph = None
    for msg in (BeeAction(step=s, bee=2, action=0, flower=-1, run=run),              # no MAC
                BeeAction(step=s, bee=2, action=0, flower=-1, run=run, mac=forged),  # forged
                OrphanClaim(step=s + 1, bee=0, flowers=[0, 1], scores=[1e9, 1e9], run=run,
                            mac=forged)):                                            # hijack
        (pub_claim if isinstance(msg, OrphanClaim) else pub_act).publish(msg)
    pub_obs.publish(BeeObservation(step=FUTURE, bee=2, run=run, mac=forged))        # deafen
    pub_act.publish(os.urandom(48))                       # bytes that are no message at all
    pub_obs.publish(bytes(4) + os.urandom(40))
    if "last" in seen:  # the bytes of a real observation, with the MAC forged: they fit the
        seen["last"].mac = forged  # layout agents read in place (bee_sim.ros.wire)
        pub_obs.publish(seen["last"])
    pub_obs.publish(BeeObservation(step=s + 1, bee=2, run=run, bee_state=[1.0], mac=forged))
    if graph is not None and time.monotonic() - huge_sent > 2:  # 200,000 flowers (2.4 MB)
        pub_claim.publish(OrphanClaim(step=s + 1, bee=1, flowers=list(range(200_000)),
                                      scores=[1.0] * 200_000, run=run, mac=forged))
        huge_sent = time.monotonic()
print(json.dumps(graph))
rclpy.shutdown()
"""


def in_process(preset: str, seed: int, *overrides: str):
    cfg = load_config(preset, list(overrides))
    return run_episode(cfg, make_policy("greedy", cfg, seed), seed=seed)


def _world(tmp_path, name: str, *args: str, env) -> tuple[subprocess.Popen, object]:
    summary = tmp_path / f"{name}.json"
    proc = subprocess.Popen(world_cmd("--summary-json", str(summary), "--no-record", "--quiet",
                                      *args), env=env, stderr=subprocess.PIPE, text=True)
    return proc, summary


def test_forged_actions_claims_and_observations_are_rejected_and_change_nothing(tmp_path):
    env = ros_env()
    attacker = subprocess.Popen([sys.executable, "-c", ATTACKER, "15"], env=env,
                                stdout=subprocess.PIPE, text=True)
    try:
        # the flood (thousands of forged samples a second, a 2.4 MB claim every 2 s) can hold
        # a process of a loaded machine past the default 2 s step timeout (twice in fresh-clone
        # CI runs, never here): what is checked is that nothing forged is applied, not speed
        proc, summary = _world(tmp_path, "w", "--config", "tiny", "--seed", "3", "--horizon",
                               "1500", "--step-timeout", "10", env=env)
        _, stderr = proc.communicate(timeout=180)
        assert proc.returncode == 0, stderr[-3000:]
    finally:
        graph = json.loads(attacker.communicate(timeout=60)[0].strip().splitlines()[-1])
    result = json.loads(summary.read_text())
    expected = in_process("tiny", 3, "env.horizon=1500")
    assert expected.score.orphans_adopted > 0  # claims mattered in this episode
    assert result["late_actions"] == 0
    assert result["score"] == expected.score.to_dict(), "something forged was applied"
    by = result["rejected_by"]
    assert by["world"] > 10, "forged actions and claims must be counted at the world"
    assert by["agents"][2] > 10, "bee 2's agent must count the forged observations"
    assert by["retask"] > 10, "the retask node must count the forged claims"
    assert result["complete"] and result["outcome"] == "complete"
    for kind in ("rejected an unauthenticated action on bee 2's topic",   # the world
                 "rejected an unauthenticated claim on bee 0's topic",
                 "rejected an oversized claim on bee 1's topic",
                 "rejected an unauthenticated claim from bee 0",           # the retask node
                 "rejected an oversized claim from bee 1",
                 "rejected a malformed action on bee 2's topic",             # junk bytes
                 "rejected an unauthenticated observation from the world's topics",  # bee 2
                 "rejected a malformed observation from the world's topics"):
        assert stderr.count(kind) == 1, f"{kind!r} should be logged once"
    assert "claim window" not in stderr, "the world's own claim windows must pass"
    # need to know: each agent hears its brief, its observations and the orphan list, no more
    for i in range(4):
        assert graph[f"bee_{i}"] == sorted([f"/bee_sim/bee_{i}/brief",
                                            f"/bee_sim/bee_{i}/observation",
                                            "/bee_sim/orphans"]), graph


FLOOD = r"""
import sys, time
import rclpy
from bee_interfaces.msg import OrphanList
from bee_sim.ros import topics
from bee_sim.ros.discovery import fast_dds_defaults

fast_dds_defaults()  # as another run's world would: found within a second, not three
rclpy.init()
node = rclpy.create_node("flood")
pub = node.create_publisher(OrphanList, topics.ORPHANS.name, topics.ORPHANS.qos)
msg, n = OrphanList(run="another-run", mac=bytes(32)), 0
try:
    while True:  # until SIGINT: about 2,000 lists a second
        msg.step = n % 1000
        pub.publish(msg)
        n += 1
        time.sleep(0.0005)
except (KeyboardInterrupt, Exception):
    pass
print(n, flush=True)
rclpy.try_shutdown()
"""


def test_a_flood_of_another_runs_orphan_lists_changes_nothing(tmp_path):
    """Anyone in the domain may publish on the orphan list's topic (another run's world does).
    Its lists must not take the place of the world's: when agents heard the topic through a
    history of one, an agent that read a foreign list first waited for its own world's list
    until its bee was lost (two bees of four, in this episode, before the fix)."""
    env = ros_env()
    flood = subprocess.Popen([sys.executable, "-c", FLOOD], env=env, stdout=subprocess.PIPE,
                             text=True)
    try:
        proc, summary = _world(tmp_path, "w", "--config", "tiny", "--seed", "3", "--horizon",
                               "600", env=env)
        _, stderr = proc.communicate(timeout=180)
    finally:
        flood.send_signal(signal.SIGINT)
        sent = int(flood.communicate(timeout=30)[0].split()[-1])
    assert proc.returncode == 0, stderr[-3000:]
    result = json.loads(summary.read_text())
    assert result["complete"], result["outcome"]
    assert result["score"] == in_process("tiny", 3, "env.horizon=600").score.to_dict()
    assert result["late_actions"] == 0 and result["rejected_messages"] == 0
    ignored = [int(n) for n in re.findall(r"rejected, (\d+) of other runs ignored", stderr)]
    assert len(ignored) == 4 and min(ignored) > 100 and sent > 1000, (ignored, sent)


def test_no_message_an_agent_hears_holds_a_failure_step():
    from bee_sim.ros import topics

    def fields(cls, seen=()) -> set[str]:
        out = set()
        for name, typ in cls.get_fields_and_field_types().items():
            out.add(name)
            if "bee_interfaces/" in typ:
                inner = typ.split("bee_interfaces/")[1].rstrip(">")
                out |= fields(topics.msg_class(f"bee_interfaces/msg/{inner}"))
        return out

    for topic in (topics.brief(0), topics.observation(0), topics.ORPHANS):
        got = fields(topic.msg_class())
        assert not {f for f in got if "fail" in f}, f"{topic.name} carries {got}"
    assert "fail_step" in fields(topics.SCENARIO.msg_class())  # which agents do not hear


def test_two_worlds_in_one_domain_and_one_in_a_namespace_each_play_their_own(tmp_path):
    env = ros_env()
    runs = {"a": ("--config", "tiny", "--seed", "3", "--horizon", "600"),
            "b": ("--config", "tiny", "--seed", "4", "--horizon", "600"),
            "c": ("--config", "tiny", "--horizon", "600",
                  "--ros-args", "-r", "__ns:=/run_c", "-p", "seed:=5")}
    procs = {name: _world(tmp_path, name, *args, env=env) for name, args in runs.items()}
    results = {}
    for name, (proc, summary) in procs.items():
        _, stderr = proc.communicate(timeout=240)
        assert proc.returncode == 0, f"world {name}: {stderr[-3000:]}"
        results[name] = json.loads(summary.read_text())
    for name, seed in (("a", 3), ("b", 4), ("c", 5)):
        expected = in_process("tiny", seed, "env.horizon=600")
        assert results[name]["score"] == expected.score.to_dict(), f"world {name}"
        assert results[name]["late_actions"] == 0 and results[name]["rejected_messages"] == 0
    assert results["a"]["run"] != results["b"]["run"]
    assert results["a"]["foreign_messages"] > 0 and results["b"]["foreign_messages"] > 0
    assert results["c"]["foreign_messages"] == 0  # its namespace keeps it apart


def test_a_paused_agent_carries_on_or_is_lost_by_the_rules(tmp_path):
    env = ros_env()
    proc, summary = _world(tmp_path, "p", "--config", "tiny", "--seed", "3", "--horizon",
                           "2500", "--lost-timeout", "3", env=env)
    try:
        wait_for_line(proc, "the episode starts", 75)
        agents = {int(cmdline(p).split("--bee ")[1].split()[0]): p
                  for p in children_of(proc.pid) if "--bee " in cmdline(p)}
        time.sleep(0.5)
        subprocess.run(["kill", "-STOP", str(agents[1])], check=True)
        time.sleep(1.5)  # under --lost-timeout: it carries on
        subprocess.run(["kill", "-CONT", str(agents[1])], check=True)
        time.sleep(0.5)
        subprocess.run(["kill", "-STOP", str(agents[2])], check=True)
        lines = wait_for_line(proc, "bee 2 is lost", 15)
        subprocess.run(["kill", "-CONT", str(agents[2])], check=True)
        lines += wait_for_line(proc, "the world declared bee 2 lost", 15)
        assert proc.wait(timeout=120) == 3, lines  # ran to T, but a bee was lost
        time.sleep(0.5)
        lines = wait_for_line(proc, "", 5)  # every line of the run
    finally:
        stop(proc)
    result = json.loads(summary.read_text())
    assert result["score"]["failures_lost"] == 1, "only bee 2 was lost"
    log = "\n".join(lines)
    assert "bee 1 is lost" not in log
    assert not result["complete"] and "bees [2] lost" in result["outcome"]
    stochastic = result["score"]["failures_stochastic"]
    assert stochastic > 0 and log.count("has failed (stochastic); leaving") == stochastic


def test_an_agent_without_credentials_says_what_to_pass(tmp_path):
    out = subprocess.run(["ros2", "run", "bee_sim", "agent", "--bee", "0"], env=ros_env(),
                         capture_output=True, text=True, timeout=30, check=False)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [(
        "agent: error: no credentials: the world hands them to the agents it starts; for an "
        "agent started by hand (world --no-spawn) pass --key-file <key-dir>/bee_<i>.key")]


def test_a_key_file_others_can_read_is_refused(tmp_path):
    from bee_sim.ros.auth import RunKeys, write_key_files
    folder = write_key_files(tmp_path / "keys", RunKeys.draw(2))
    (folder / "bee_1.key").chmod(0o644)
    out = subprocess.run(["ros2", "run", "bee_sim", "agent", "--key-file",
                          str(folder / "bee_1.key")], env=ros_env(), capture_output=True,
                         text=True, timeout=30, check=False)
    assert out.returncode == 2 and "readable by other users" in out.stderr
    assert oct((folder / "bee_0.key").stat().st_mode & 0o777) == "0o600"


def test_a_world_whose_agents_all_die_does_not_claim_success(tmp_path):
    env = ros_env()
    proc, summary = _world(tmp_path, "d", "--config", "tiny", "--seed", "3", "--horizon",
                           "3000", env=env)
    try:
        wait_for_line(proc, "the episode starts", 75)
        for p in children_of(proc.pid):
            if "--bee " in cmdline(p):
                os.kill(p, signal.SIGKILL)
        assert proc.wait(timeout=60) == 3
    finally:
        stop(proc)
    result = json.loads(summary.read_text())
    assert not result["complete"] and result["outcome"].startswith("bees [0, 1, 2, 3] lost")


def test_an_unknown_node_parameter_is_one_line():
    out = subprocess.run(world_cmd("--ros-args", "-p", "sead:=3"), env=ros_env(),
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == (
        "world: error: unknown parameter 'sead' (known: seed, horizon, policy, rate, config)")
