"""The distributed service, run for real: one process per bee, the retask node, real DDS."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from ros_helpers import (
    alive,
    children_of,
    cmdline,
    ros_env,
    run_world,
    shm_ports,
    stop,
    wait_for_line,
    world_cmd,
)
from rosbags.highlevel import AnyReader

from bee_sim.config import load_config
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
from bee_sim.ros import topics
from bee_sim.ros.node_util import LEAVE_GAP_S, LEAVE_S, PeerLiveliness
from bee_sim.ros.recording import read_recording
from bee_sim.ros.world_node import bees_per_process

ROOT = Path(__file__).resolve().parents[1]


def in_process(preset: str, seed: int, *overrides: str):
    cfg = load_config(preset, list(overrides))
    return run_episode(cfg, make_policy("greedy", cfg, seed), seed=seed)


@pytest.mark.parametrize("preset, seed", [("tiny", 3), ("default", 7)])
def test_distributed_greedy_equals_in_process(tmp_path, preset, seed):
    result, _ = run_world(tmp_path, "--config", preset, "--seed", str(seed), "--horizon", "60",
                          "--no-record")
    expected = in_process(preset, seed, "env.horizon=60")
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()
    assert result["late_actions"] == 0 and result["rejected_messages"] == 0
    assert expected.score.orphans_adopted > 0 or preset == "default"  # retask was exercised


@pytest.mark.parametrize("policy", ["pg", "hdrl"])
def test_distributed_learned_policy_acts_as_in_process(tmp_path, policy):
    """10 agent processes with a shipped learned policy: pg in torch (it samples, and a bee
    in its own process draws exactly what the in-process policy draws for it), hdrl in ONNX
    Runtime (no torch). Every bee's actions and the score are the in-process policy's."""
    weights = tmp_path / f"{policy}_weights{'.onnx' if policy == 'hdrl' else '.pt'}"
    shutil.copyfile(ROOT / "checkpoints" / f"{policy}{weights.suffix}", weights)
    result, _ = run_world(tmp_path, "--seed", "7", "--horizon", "40", "--policy", policy,
                          "--checkpoint", str(weights), "--no-record", timeout=300)
    cfg = load_config("default", ["env.horizon=40"])
    expected = run_episode(cfg, make_policy(policy, cfg, 7), seed=7)
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()
    assert result["late_actions"] == 0


def test_tiny_run_adopts_orphans_through_the_retask_node(tmp_path):
    result, _ = run_world(tmp_path, "--config", "tiny", "--seed", "3", "--no-record")
    assert result["score"]["orphans_adopted"] == in_process("tiny", 3).score.orphans_adopted > 0


def test_several_bees_per_process_play_the_in_process_episode(tmp_path):
    """`--bees-per-process 3`: 4 bees in 2 `agents` processes, each bee still its own node
    with its own key: the same actions and score as in process."""
    summary = tmp_path / "s.json"
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--seed", "3", "--horizon", "120",
                                      "--bees-per-process", "3", "--no-record", "--quiet",
                                      "--summary-json", str(summary)),
                            env=ros_env(), stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        agents = sorted(cmdline(p).split("--bees ")[1].split()[0]
                        for p in children_of(proc.pid) if "/agents --bees" in cmdline(p))
        assert agents == ["0-2", "3-3"], agents
        mapped = {pid: ports for pid in (proc.pid, *children_of(proc.pid))
                  if (ports := shm_ports(pid))}
        assert not mapped, f"the run's processes use shared memory, not UDP alone: {mapped}"
        assert proc.wait(timeout=120) == 0
    finally:
        stop(proc)
    result = json.loads(summary.read_text())
    expected = in_process("tiny", 3, "env.horizon=120")
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()
    assert expected.score.orphans_adopted > 0 and result["late_actions"] == 0


def test_the_large_preset_plays_its_in_process_episode_with_few_processes(tmp_path):
    """By default 40 bees go in 10 processes of 4 (one process each, 42 DDS participants,
    seldom starts on one host: docs/ros.md, Discovery): the episode is the in-process one."""
    assert [bees_per_process(None, n) for n in (4, 10, 11, 40, 160)] == [1, 1, 2, 4, 16]
    assert bees_per_process(1, 40) == 1  # one process per bee, when asked
    result, _ = run_world(tmp_path, "--config", "large_40", "--horizon", "25", "--no-record",
                          timeout=180)
    expected = in_process("large_40", 7, "env.horizon=25")
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()
    assert result["late_actions"] == 0 and expected.score.orphans > 0


def test_a_killed_process_of_several_bees_loses_exactly_its_bees(tmp_path):
    env = ros_env()
    summary = tmp_path / "s.json"
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--seed", "1", "--horizon", "400",
                                      "--set", "failures.fraction=0.0", "--rate", "100",
                                      "--bees-per-process", "2", "--no-record",
                                      "--summary-json", str(summary), "--quiet"),
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        time.sleep(0.5)
        victim = next(p for p in children_of(proc.pid) if "--bees 2-3" in cmdline(p))
        os.kill(victim, signal.SIGKILL)
        lines = wait_for_line(proc, "bee 3 is lost", 20)
        assert proc.wait(timeout=60) == 3, lines
        result = json.loads(summary.read_text())
        assert result["outcome"].startswith("bees [2, 3] lost"), result["outcome"]
        score = result["score"]
        assert score["failures_lost"] == 2 and score["steps"] == 400
        assert score["orphans_adopted"] > 0, "the lost bees' tasks are retasked"
    finally:
        stop(proc)
        for p in children_of(proc.pid):
            os.kill(p, signal.SIGKILL)


def test_a_killed_agent_is_lost_and_its_tasks_retasked(tmp_path):
    env = ros_env()
    summary = tmp_path / "s.json"
    # 50 Hz, so that only the killed agent is late: at 100 Hz a loaded CI machine made the
    # live bees late too (3 of them, once in many runs)
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--seed", "1", "--horizon", "400",
                                      "--set", "failures.fraction=0.0", "--rate", "50",
                                      "--no-record", "--summary-json", str(summary), "--quiet"),
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        time.sleep(0.5)
        victim = next(p for p in children_of(proc.pid) if "--bee 1" in cmdline(p))
        killed_at = time.monotonic()
        os.kill(victim, signal.SIGKILL)
        lines = wait_for_line(proc, "bee 1 is lost", 20)
        noticed = time.monotonic() - killed_at
        assert noticed < 5.0, f"the world took {noticed:.1f} s to notice"
        assert proc.wait(timeout=60) == 3, lines  # ran to T, but not complete: a bee was lost
        result = json.loads(summary.read_text())
        assert not result["complete"] and result["outcome"].startswith("bees [1] lost")
        score = result["score"]
        assert score["failures_lost"] == 1 and score["failures_stochastic"] == 0
        assert score["orphans"] > 0 and score["steps"] == 400
        assert score["orphans_adopted"] > 0
        late = result["late_at"]   # the killed agent's steps until the world noticed, no other
        assert len(late) == result["late_actions"] > 0 and {b for _, b in late} == {1}, late
        time.sleep(1.0)
        assert not [p for p in children_of(proc.pid) if alive(p)], "stray processes"
    finally:
        stop(proc)


@pytest.mark.parametrize("victim, who", [("agent --bee 0", "bee 0's agent"),
                                         ("retask", "the retask node")])
def test_a_process_discovery_never_finds_is_started_again(tmp_path, victim, who):
    """The victim's first process stops before it starts (SIGSTOP, through a `ros2` on PATH
    that does it once): DDS never matches it, so after --rejoin-after the world stops it and
    starts it again, and the episode is the in-process one."""
    shim = tmp_path / "bin" / "ros2"
    shim.parent.mkdir()
    shim.write_text(f"""#!/usr/bin/env bash
# a wrapper of bee_sim.ros.ros2cli (so that one does not hand every command back to it)
if [[ " $* " == *" {victim} "* && ! -e "$0.stopped" ]]; then
  touch "$0.stopped"; kill -STOP $$
fi
exec {shutil.which("ros2")} "$@"
""")
    shim.chmod(0o755)
    env = ros_env()
    env["PATH"] = f"{shim.parent}:{env['PATH']}"
    result, stderr = run_world(tmp_path, "--config", "tiny", "--seed", "3", "--rejoin-after",
                               "6", "--no-record", env=env)
    assert shim.with_suffix(".stopped").exists(), f"the shim never stopped {who}"
    again = [line.split(" (pid")[0] for line in stderr.splitlines()
             if "starting it again" in line]
    # the victim for certain; on a busy machine another may still be unmatched at 6 s too
    assert f"[world] {who}" in again and len(again) == len(set(again)), stderr[-2000:]
    expected = in_process("tiny", 3)
    np.testing.assert_array_equal(np.array(result["actions"]), expected.actions)
    assert result["score"] == expected.score.to_dict()


def test_a_lapsed_lease_is_not_a_gone_world_while_the_world_still_sends():
    """On a busy machine the world's 1 s liveliness lease can lapse while it still steps:
    agents and the retask node leave only when it is also silent (one left a stepping world
    once, with three worlds on two cores)."""
    world = PeerLiveliness(grace=0.05)
    world.on_change(SimpleNamespace(alive_count=1))
    world.on_change(SimpleNamespace(alive_count=0))
    time.sleep(0.1)
    assert world.gone                  # the lease lapsed over a grace ago
    assert not world.left(silent=0.01)  # but the world was heard a moment ago
    assert world.left(silent=0.1)
    world.on_change(SimpleNamespace(alive_count=1))
    assert not world.gone and not world.left(silent=10.0)


def test_a_killed_world_takes_agents_and_retask_with_it(tmp_path):
    env = ros_env()
    run = tmp_path / "cut"          # a bag directory
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--horizon", "5000", "--rate", "50",
                                      "--record", str(run), "--quiet"),
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        time.sleep(2.0)
        kids = children_of(proc.pid)
        assert len(kids) == 5  # 4 agents + retask
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(alive(p) for p in kids):
            time.sleep(0.2)
        survivors = [(p, cmdline(p)) for p in kids if alive(p)]
        assert not survivors, f"agents or retask outlived the world: {survivors}"
        rec = read_recording(run)  # cut by the crash: everything up to the last chunk reads
        assert rec.truncated and rec.summary() is None
        assert rec.scenario()[0].seed == 7  # the default seed
        steps = [m.step for _, m, _ in rec.messages([topics.STEPS.name])]
        assert steps and steps == list(range(len(steps)))
        # recover, and an independent reader (rosbags) reads every step the crash left
        out = subprocess.run(["ros2", "run", "bee_sim", "recover", str(run)], env=env,
                             capture_output=True, text=True, timeout=60, check=False)
        assert out.returncode == 0, out.stderr
        with AnyReader([run]) as reader:
            wanted = [c for c in reader.connections if c.topic == topics.STEPS.name]
            got = [reader.deserialize(raw, c.msgtype).step
                   for c, _, raw in reader.messages(connections=wanted)]
        assert got == steps
    finally:
        stop(proc)
        for p in children_of(proc.pid):
            os.kill(p, signal.SIGKILL)


def test_weights_of_another_policy_are_one_line_before_anything_starts():
    proc = subprocess.run(world_cmd("--policy", "hdrl", "--checkpoint",
                                    str(ROOT / "checkpoints" / "pg.onnx")),
                          env=ros_env(), capture_output=True, text=True, timeout=30, check=False)
    assert proc.returncode == 2
    pg = ROOT / "checkpoints" / "pg.onnx"
    assert proc.stderr.strip().splitlines() == [
        f"world: error: ONNX policy {pg}: holds a pg policy, not hdrl"]


def test_bad_config_is_one_line_before_anything_starts(tmp_path):
    proc = subprocess.run(world_cmd("--set", "env.grid=abc"), env=ros_env(), capture_output=True,
                          text=True, timeout=30, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "world: error: --set: env.grid: expected an integer, got 'abc'"


def test_ros2_run_resolves_through_the_ament_index():
    proc = subprocess.run(["ros2", "run", "bee_sim", "no_such_exe"], capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 1 and "No executable found: 'no_such_exe'" in proc.stderr
    assert "world" in proc.stderr and "agent" in proc.stderr
    proc = subprocess.run(["ros2", "run", "no_such_pkg", "x"], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 1 and "Package 'no_such_pkg' not found" in proc.stderr


def test_ctrl_c_leaves_a_complete_recording_and_no_processes(tmp_path):
    """Started as a script's background job is (`world &`, `nohup`): with SIGINT ignored, which
    Python then leaves ignored unless the world takes it. It did not, and played on."""
    env = ros_env()
    run = tmp_path / "run"          # a bag directory
    ignoring_sigint = ["sh", "-c", 'trap "" INT; exec "$@"', "sh"]   # exec keeps SIG_IGN
    proc = subprocess.Popen([*ignoring_sigint, *world_cmd(
        "--config", "tiny", "--horizon", "5000", "--rate", "100", "--record", str(run),
        "--quiet")], env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        time.sleep(1.0)
        kids = children_of(proc.pid)
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            left = [(p, cmdline(p)) for p in kids if alive(p)]
            proc.kill()
            pytest.fail(f"the world did not exit within 30 s of Ctrl-C; children alive: "
                        f"{left}; its stderr ends: {proc.stderr.read()[-2000:]!r}")
        assert code == 130
        rec = read_recording(run)
        assert not rec.truncated
        summary = rec.summary()
        said = "" if summary is not None else proc.stderr.read()[-2000:]
        assert summary is not None, f"no summary in the bag; the world's stderr ends: {said!r}"
        assert not summary.complete and summary.steps > 10
        assert rec.topics["/bee_sim/steps"].count == summary.steps
        assert not [p for p in kids if alive(p)], "the world left processes behind"
    finally:
        stop(proc)


def test_without_the_retask_node_the_world_settles_claims_itself(tmp_path):
    env = ros_env()
    summary = tmp_path / "s.json"
    # lockstep, and a horizon long enough that the first failure comes after the kill
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--seed", "3", "--horizon", "3000",
                                      "--claim-timeout", "0.5", "--no-record", "--quiet",
                                      "--summary-json", str(summary)),
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_line(proc, "the episode starts", 75)
        retask = next(p for p in children_of(proc.pid) if "/retask " in cmdline(p))
        os.kill(retask, signal.SIGKILL)
        wait_for_line(proc, "settles claims itself", 30)
        assert proc.wait(timeout=60) == 0
        result = json.loads(summary.read_text())
        expected = in_process("tiny", 3, "env.horizon=3000")
        assert expected.score.orphans_adopted > 0 and result["late_actions"] == 0
        assert result["score"] == expected.score.to_dict()  # the same rule, the same claims
    finally:
        stop(proc)


def test_the_readme_path_source_install_setup_bash_alone_runs_and_records(tmp_path):
    """No venv on PATH, no AMENT_PREFIX_PATH: only `source install/setup.bash`, as the README's
    by-hand set-up ends. The recording needs the wheels' .msg files (visualization_msgs)."""
    root = Path(__file__).resolve().parents[1]
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin",
           "ROS_DOMAIN_ID": ros_env()["ROS_DOMAIN_ID"]}
    bag = tmp_path / "run"
    script = (f"source {root}/install/setup.bash && ros2 run bee_sim world --config tiny "
              f"--horizon 20 --quiet --record {bag}")
    out = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert read_recording(bag).summary().complete


def test_ctrl_c_inside_a_held_block_waits_for_its_end():
    """A step is applied and its record sent whole: Ctrl-C or SIGTERM inside
    `held_interrupts()` is raised when the block ends, never between its lines (a step
    record once went missing from the recording of an interrupted run). Outside a block
    either signal interrupts at once."""
    code = ("import os, signal, sys, time; from bee_sim.ros.node_util import "
            "held_interrupts, interrupt_on_sigint_and_sigterm as take\n"
            "take(); done = []\n"
            "for sig in (signal.SIGINT, signal.SIGTERM):\n"
            "    try:\n"
            "        with held_interrupts():\n"
            "            with held_interrupts():\n"
            "                os.kill(os.getpid(), sig); time.sleep(0.05); done.append('inner')\n"
            "            time.sleep(0.05); done.append('outer')\n"
            "        done.append('after')\n"
            "    except KeyboardInterrupt:\n"
            "        done.append('interrupted')\n"
            "try:\n"
            "    os.kill(os.getpid(), signal.SIGINT); time.sleep(0.5); done.append('unheld')\n"
            "except KeyboardInterrupt:\n"
            "    done.append('at once')\n"
            "print(' '.join(done))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=30, check=False)
    assert out.stdout.split() == ["inner", "outer", "interrupted"] * 2 + ["at", "once"], out


def test_a_hung_teardown_does_not_keep_a_finished_process_alive():
    """Fast DDS can deadlock tearing a participant down (eProsima/Fast-DDS#6502); a finished
    process arms exit_within first, so it leaves with its own exit code anyway."""
    hang = ("import sys, time; from bee_sim.ros.node_util import exit_within; "
            "exit_within(0.5, 3, 'world'); time.sleep(60)")  # the teardown that never returns
    t = time.monotonic()
    done = subprocess.run([sys.executable, "-c", hang], check=False, capture_output=True,
                          text=True, timeout=30)
    assert done.returncode == 3, done.stderr
    assert time.monotonic() - t < 20
    assert "the DDS teardown has hung" in done.stderr
    # the hang as Fast DDS does it: blocked in C with the GIL held, so no Python thread runs
    hold = ("import ctypes, sys; from bee_sim.ros.node_util import exit_within; "
            "exit_within(0.5, 3, 'world'); ctypes.PyDLL(None).sleep(60)")
    t = time.monotonic()
    done = subprocess.run([sys.executable, "-c", hold], check=False, capture_output=True,
                          text=True, timeout=30)
    assert done.returncode == 1 and time.monotonic() - t < 20, done.stderr
    assert "Timeout" in done.stderr  # faulthandler's dump of the hung stacks


GRAPH_PROBE = r"""
import json, sys, time
import rclpy
from bee_sim.ros import topics
rclpy.init()
node = rclpy.create_node("probe")
time.sleep(3.0)  # discovery
print(json.dumps({bee: node.count_publishers(topics.action(bee).name) for bee in range(4)}))
rclpy.try_shutdown()
"""


@pytest.mark.parametrize("end", ["over", "killed"])
def test_a_failed_bees_agent_leaves_the_graph_and_its_process_ends_with_the_world(tmp_path,
                                                                                  end):
    """A failed bee's agent takes its endpoints out of the graph one by one, and its process
    (its DDS participant) lingers until the world is over: reaped at the episode's end, or by
    itself once the world is gone (the world killed), so a participant does not leave
    mid-episode (docs/ros.md). Seed 2 of tiny at T = 1000: bee 2 fails at step 117, bee 3
    at step 274."""
    env = ros_env()
    proc = subprocess.Popen(world_cmd("--config", "tiny", "--seed", "2", "--horizon", "1000",
                                      "--rate", "50", "--no-record"),
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        lines = wait_for_line(proc, "bee 2 has failed (stochastic); leaving", 90)
        agents = {int(cmdline(p).split("--bee ")[1].split()[0]): p
                  for p in children_of(proc.pid) if "--bee " in cmdline(p)}
        time.sleep(LEAVE_S)
        probe = subprocess.run([sys.executable, "-c", GRAPH_PROBE], env=env, check=False,
                               capture_output=True, text=True, timeout=60)
        assert probe.returncode == 0, probe.stderr
        publishers = json.loads(probe.stdout.splitlines()[-1])
        assert proc.poll() is None, "the episode must still be playing"
        assert publishers["2"] == 0 and publishers["0"] == publishers["1"] == 1, publishers
        assert alive(agents[2]), "bee 2's process lingers until the world is over"
        kids = children_of(proc.pid)
        if end == "over":
            assert proc.wait(timeout=60) == 0, lines
        else:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(alive(p) for p in kids):
            time.sleep(0.2)
        assert not [(p, cmdline(p)) for p in kids if alive(p)], "processes outlived the world"
    finally:
        stop(proc)
        for p in children_of(proc.pid):
            os.kill(p, signal.SIGKILL)


STOPPED = """
import sys
import rclpy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from bee_sim.ros import node_util as nu
rclpy.init(signal_handler_options=SignalHandlerOptions.ALL)
node = rclpy.create_node("leaver")
for i in range(30):
    node.create_publisher(String, f"t{i}", 10)
executor = nu.make_executor(node)

def body():  # as an agent's main: its bee was declared lost, so its status is 1
    print("started", flush=True)
    if sys.argv[1] == "leave":
        print(nu.leave_quietly(executor, [node]), flush=True)
    else:
        nu.linger(executor, lambda: False)
    return 1

sys.exit(nu.run_main(body))
"""


@pytest.mark.parametrize("stage, signal_", [("leave", signal.SIGTERM), ("leave", signal.SIGINT),
                                            ("linger", signal.SIGTERM)])
def test_a_process_stopped_while_leaving_keeps_its_status(stage, signal_):
    """Reaped (SIGTERM: the world reaps a lingering agent at the episode's end) or stopped
    (Ctrl-C) in the middle of its goodbyes or while it lingers, a leaving agent exits with its
    bees' status (1 for a bee the world declared lost), not run_main's 0 for a shutdown, and
    without a traceback; stopped in its goodbyes, it says no more of them."""
    proc = subprocess.Popen([sys.executable, "-c", STOPPED, stage], env=ros_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "started"
        time.sleep(0.4)  # a few goodbyes of 36, 50 ms apart
        proc.send_signal(signal_)
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 1, err
        if stage == "leave":
            assert out.strip() == "False" and "Traceback" not in err, (out, err)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_process_leaving_mid_episode_says_goodbye_one_entity_at_a_time():
    """An agent whose bee failed leaves a world that plays on: its endpoints leave DDS one at
    a time, each when it is said goodbye to (the executor holds a destroyed entity until it
    spins), so the goodbyes do not make the next step's actions late; a process of many
    nodes still leaves within LEAVE_S. The graph is read by a node of the same participant
    before each pause."""
    leave = """
import json, os, sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from bee_sim.ros import node_util as nu
rclpy.init()
nodes = [Node(f"leaver_{i}") for i in range(int(sys.argv[1]))]
for node in nodes:
    node.create_publisher(String, "a", 10); node.create_publisher(String, "b", 10)
    node.create_subscription(String, "c", lambda m: None, 10)
watcher = Node("watcher")
executor = nu.make_executor(*nodes)
executor.spin_once(timeout_sec=0.1)
def in_dds():
    return (watcher.count_publishers("a") + watcher.count_publishers("b")
            + watcher.count_subscribers("c"))
def counts():
    return [sum(len(list(getattr(n, kind))) for n in nodes)
            for kind in ("publishers", "subscriptions", "services")]
seen, sleep = [], time.sleep
def pause(seconds):
    seen.append(in_dds())
    sleep(seconds)
nu.time.sleep = pause
endpoints = sum(counts()) - len(nodes)  # the parameter-event publishers go with destroy_node
start = time.monotonic()
nu.leave_quietly(executor, nodes)
took = time.monotonic() - start
seen.append(in_dds())
print(json.dumps(dict(endpoints=endpoints, took=took, left=counts(), seen=seen)))
for node in nodes:
    node.destroy_node()
rclpy.try_shutdown(); os._exit(0)
"""
    for n in (1, 4):
        done = subprocess.run([sys.executable, "-c", leave, str(n)], env=ros_env(),
                              check=False, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        out = json.loads(done.stdout.splitlines()[-1])
        assert out["left"] == [n, 0, 0], out            # only the parameter-event publishers
        assert out["endpoints"] >= 9 * n                 # 2 + 1 of each node's, and services
        seen = out["seen"]                               # a, b and c in DDS, before each pause
        assert seen[0] == 3 * n and seen[-1] == 0, seen  # gone when said goodbye, not later
        assert all(0 <= x - y <= 1 for x, y in itertools.pairwise(seen)), seen  # singly
        gap = min(LEAVE_GAP_S, LEAVE_S / out["endpoints"])
        assert out["took"] >= out["endpoints"] * gap * 0.9, out   # apart
        assert out["took"] < LEAVE_S + 3.0, out          # a process of many nodes too
