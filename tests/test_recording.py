"""MCAP recording, the tolerant reader, `inspect` and `replay`, on recordings built in process.

The recordings are what a run of the service writes (scenario, per-step StepRecords and
observations, failures, the summary), made here by stepping the core the way the world node
does (begin_step, claims settled with resolve_claims, end_step with the winners), so these
tests need no world node. ROS traffic uses a domain of its own and UDP only (no /dev/shm).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("mcap")

import rclpy
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_ros2.reader import read_ros2_messages
from PIL import Image
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from bee_interfaces.msg import FailureEvent, StepRecord
from bee_sim.config import load_config
from bee_sim.core import CAUSES, World, generate
from bee_sim.core.claims import resolve_claims
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
from bee_sim.ros import inspect_main, replay_main, topics
from bee_sim.ros.convert import observation_to_msg, scenario_to_msg, summary_msg
from bee_sim.ros.recorded_run import load_run
from bee_sim.ros.recording import (
    Recorder,
    RecordingError,
    qos_from_yaml,
    qos_to_yaml,
    read_recording,
)

SEED = 2          # tiny + greedy: two failures, seven adoptions
T0 = 1_700_000_000_000_000_000
DT = 1_000_000    # 1 ms per step
CHUNK = 16 * 1024
ROOT = Path(__file__).resolve().parents[1]


def record_episode(path: Path, cfg, seed: int = SEED, lose: dict[int, int] | None = None,
                   chunk_size: int = CHUNK) -> tuple[Counter, object]:
    """Write a greedy episode as the world node would; returns (messages per topic, Score).

    `lose` {step: bee} fails that bee's agent as "lost" before the step, as the world does
    with an agent that went silent.
    """
    lose = lose or {}
    scenario = generate(cfg, seed)
    policy = make_policy("greedy", cfg, seed)
    policy.reset(seed)
    world = World(cfg, [scenario])
    counts: Counter = Counter()
    with Recorder(path, topics.all_topics(world.N), chunk_size=chunk_size) as rec:
        def write(topic: str, msg, stamp: int) -> None:
            rec.write(topic, msg, stamp)
            counts[topic] += 1

        def failures(alive_before: np.ndarray, stamp: int) -> None:
            for i in np.flatnonzero(alive_before & ~world.alive[0]):
                orphaned = [int(j) for j in np.flatnonzero((world.owner[0] == i)
                                                           & ~world.harvested[0])]
                write(topics.FAILURES.name, FailureEvent(step=world.t, bee=int(i),
                                                         cause=CAUSES[world.cause[0, i]],
                                                         orphaned=orphaned), stamp)

        write(topics.SCENARIO.name, scenario_to_msg(scenario, cfg, "greedy"), T0)
        failures(np.ones(world.N, bool), T0)
        while world.t < world.horizon:
            t = world.t
            stamp = T0 + (t + 1) * DT
            if t in lose:
                before = world.alive[0].copy()
                world.lose(0, [lose[t]])
                failures(before, stamp)
            for i in np.flatnonzero(world.alive[0]):
                write(topics.observation(int(i)).name, observation_to_msg(world.obs, int(i), t),
                      stamp)
            act, claims = policy.act(world.obs)
            before = world.alive[0].copy()
            pending = world.begin_step(act)
            winners = None
            if claims is not None and world.obs.orphan_mask.any():
                winners = resolve_claims(np.asarray(claims, np.float64), *world.claim_context(),
                                         cfg.retask.adopt_threshold)
            slots = world.obs.orphan_ids[0].copy()
            res = world.end_step(pending, winners=winners)
            won = [] if winners is None else np.flatnonzero(winners[0] >= 0)
            write(topics.STEPS.name, StepRecord(
                step=t, actions=np.where(pending.acted[0], act[0], 0).astype(int).tolist(),
                acted=pending.acted[0].tolist(),
                adopted_flowers=[int(slots[o]) for o in won],
                adopted_bees=[int(winners[0, o]) for o in won],
                rewards=res.reward[0].astype(float).tolist()), stamp)
            failures(before, stamp)
        score = world.score(0)
        write(topics.SUMMARY.name, summary_msg(score, seed, "greedy", True, 0, 0),
              T0 + (world.horizon + 1) * DT)
    return counts, score


@pytest.fixture(scope="module")
def cfg():
    return load_config("tiny")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    counts, score = record_episode(path, cfg)
    return path, counts, score


def mid_chunk(index) -> int:
    return index.chunk_start_offset + index.chunk_length // 2


def sequence(rec) -> list[tuple[str, int]]:
    return [(topic, stamp) for topic, _, stamp in rec.raw_messages()]


# ---------------------------------------------------------------- the file

def test_the_helper_plays_the_same_episode_as_run_episode(recorded, cfg):
    _, counts, score = recorded
    expected = run_episode(cfg, make_policy("greedy", cfg, SEED), seed=SEED).score
    assert score == expected
    assert score.orphans_adopted > 0 and counts[topics.FAILURES.name] > 0


def test_plain_mcap_readers_see_a_rosbag2_style_file(recorded):
    path, counts, _ = recorded
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == sum(counts.values())
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
            assert schema.name.startswith(("bee_interfaces/msg/", "visualization_msgs/msg/"))
            qos = channel.metadata["offered_qos_profiles"]
            assert "reliability: reliable" in qos and "history: keep_last" in qos
        by_topic = {c.topic: c for c in summary.channels.values()}
        scenario_schema = summary.schemas[by_topic[topics.SCENARIO.name].schema_id]
        text = scenario_schema.data.decode()
        assert text.startswith("# Everything an episode")
        assert "=" * 80 + "\nMSG: bee_interfaces/Flower\n" in text
        assert "durability: transient_local" in by_topic[topics.SCENARIO.name].metadata[
            "offered_qos_profiles"]

    decoded = Counter(m.channel.topic for m in read_ros2_messages(str(path)))
    assert decoded == counts
    steps = [m.ros_msg for m in read_ros2_messages(str(path), topics=[topics.STEPS.name])]
    assert [s.step for s in steps] == list(range(40))


def test_qos_yaml_is_rosbag2s_and_reads_back():
    (profile,) = yaml.safe_load(qos_to_yaml(topics.LOCKSTEP))
    assert profile == {
        "history": "keep_last", "depth": 10, "reliability": "reliable",
        "durability": "volatile", "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 1, "nsec": 0},
        "avoid_ros_namespace_conventions": False}
    back = qos_from_yaml(qos_to_yaml(topics.LOCKSTEP))
    lockstep = topics.LOCKSTEP
    assert (back.depth, back.reliability, back.durability, back.liveliness) == (
        lockstep.depth, lockstep.reliability, lockstep.durability, lockstep.liveliness)
    assert back.liveliness_lease_duration == lockstep.liveliness_lease_duration
    assert qos_from_yaml("not: [a list") is None


def test_read_recording_gives_the_counts_and_the_scenario(recorded, cfg):
    path, counts, score = recorded
    rec = read_recording(path)
    assert not rec.truncated
    assert {name: info.count for name, info in rec.topics.items() if info.count} == counts
    assert rec.topics[topics.STEPS.name].type == "bee_interfaces/msg/StepRecord"
    scenario, rcfg = rec.scenario()
    expected = generate(cfg, SEED)
    assert scenario.to_dict() == expected.to_dict()
    assert rcfg.to_dict() == cfg.to_dict()
    assert json.loads(rec.summary().score_json) == json.loads(json.dumps(score.to_dict()))
    assert (rec.start_ns, rec.end_ns) == (T0, T0 + 41 * DT)
    topic, msg, stamp = next(iter(rec.messages([topics.STEPS.name])))
    assert topic == topics.STEPS.name and isinstance(msg, StepRecord) and stamp == T0 + DT


def test_a_recording_of_an_older_version_still_reads_as_a_run(cfg, tmp_path):
    """A scenario message written before the config split holds the learners' sections and
    lacks keys added since: the recording and the MILP's recorded run read it all the same."""
    scenario = generate(cfg, SEED)
    msg = scenario_to_msg(scenario, cfg, "greedy")
    old = cfg.to_dict()
    del old["flowers"]["soft_early_yield"]
    old["ddqn"], old["training"] = {"lr_goal": 0.001}, {"episodes": 300}
    msg.config_yaml = yaml.safe_dump(old)
    path = tmp_path / "old.mcap"
    with Recorder(path, topics.all_topics(cfg.env.bees)) as rec:
        rec.write(topics.SCENARIO.name, msg, T0)
    got, got_cfg, recorded = load_run(str(path))
    assert got.to_dict() == scenario.to_dict() and got_cfg.to_dict() == cfg.to_dict()
    assert recorded is None   # cut before its summary


# ---------------------------------------------------------------- truncation

def test_a_cut_file_reads_up_to_its_last_whole_chunk(recorded, tmp_path):
    path, _, _ = recorded
    data = path.read_bytes()
    full = sequence(read_recording(path))
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 4
    last = chunks[-1]
    # in the middle of some chunks (the last one too), then in the summary section (the
    # schemas repeated there make it a large part of a small file), and in the footer
    cuts = sorted({*(mid_chunk(c) for c in (chunks[1], chunks[3], last)),
                   int(len(data) * 0.6), int(len(data) * 0.9), len(data) - 20})
    seen = []
    for cut in cuts:
        cut_path = tmp_path / f"cut_{cut}.mcap"
        cut_path.write_bytes(data[:cut])
        rec = read_recording(cut_path)
        assert rec.truncated, cut
        got = sequence(rec)
        assert got == full[:len(got)], cut                     # a prefix, in order
        assert sum(i.count for i in rec.topics.values()) == len(got)
        assert rec.scenario()[0].seed == SEED                 # the scenario survives
        seen.append(len(got))
    assert seen == sorted(seen) and seen[0] < seen[-1] == len(full)
    # cut in the middle of the last chunk: everything before it, nothing of it
    before_last = sum(1 for _, stamp in full if stamp < last.message_start_time)
    mid = read_recording(tmp_path / f"cut_{mid_chunk(last)}.mcap")
    assert before_last <= len(sequence(mid)) < len(full)
    assert mid.summary() is None


def test_a_killed_recorder_keeps_its_finished_chunks(tmp_path):
    path = tmp_path / "killed.mcap"
    code = f"""
import os, signal, sys
sys.path.insert(0, {str(ROOT / 'tests')!r})
from test_recording import record_episode, topics
from bee_sim.config import load_config
import bee_sim.ros.recording as r
calls = {{"n": 0}}
write = r.Recorder.write
def dying_write(self, topic, msg, stamp_ns=None):
    write(self, topic, msg, stamp_ns)
    if topic == topics.STEPS.name:
        calls["n"] += 1
        if calls["n"] == 25:
            os.kill(os.getpid(), signal.SIGKILL)
r.Recorder.write = dying_write
record_episode({str(path)!r}, load_config("tiny"))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    rec = read_recording(path)
    assert rec.truncated and rec.summary() is None
    assert rec.scenario()[0].seed == SEED
    assert 0 < rec.topics[topics.STEPS.name].count <= 25
    out = subprocess.run([sys.executable, "-m", "bee_sim.ros.inspect_main", str(path)],
                         capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0 and "no summary (the recording was cut)" in out.stdout


# ---------------------------------------------------------------- foreign files

def _foreign_files(tmp_path: Path) -> list[Path]:
    rnd = tmp_path / "random.mcap"
    rnd.write_bytes(np.random.default_rng(0).bytes(5000))
    js = tmp_path / "scenario.json"
    js.write_text(json.dumps({"seed": 1, "grid": 6}))
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(name="std_msgs/msg/String", encoding="ros2msg",
                                data=b"string data\n")
        cid = w.register_channel(topic="/chatter", message_encoding="cdr", schema_id=sid)
        w.add_message(channel_id=cid, log_time=1, publish_time=1, data=b"\0\1\0\0\3\0\0\0hi\0")
        w.finish()
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    return [rnd, js, other, empty, tmp_path / "missing.mcap"]


def test_foreign_files_raise_one_line_errors(tmp_path):
    for path in _foreign_files(tmp_path):
        with pytest.raises(RecordingError) as err:
            read_recording(path)
        text = str(err.value)
        assert str(path) in text and "\n" not in text, text
    with pytest.raises(RecordingError, match="not a bee_sim recording"):
        read_recording(tmp_path / "other.mcap")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(tmp_path / "scenario.json")


def test_inspect_exits_2_with_one_line_on_foreign_files(tmp_path, capsys):
    for path in _foreign_files(tmp_path):
        assert inspect_main.main([str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err, err
        assert replay_main.main([str(path), "--render", str(tmp_path / "x.gif")]) == 2
        assert capsys.readouterr().err.count("\n") == 1


# ---------------------------------------------------------------- inspect and render

def test_inspect_prints_topics_scenario_and_summary(recorded, capsys):
    path, counts, score = recorded
    assert inspect_main.main([str(path)]) == 0
    out = capsys.readouterr().out
    for topic, n in counts.items():
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(topic + " "))
        assert line.split()[-1] == str(n) and "bee_interfaces/msg/" in line
    assert "duration:  0.041 s" in out
    assert f"seed {SEED}, grid 6x6, 4 bees, 12 flowers, horizon 40" in out
    assert f"flowers {score.flowers} of 12" in out
    assert f"adopted {score.orphans_adopted}" in out and "invalid 0, late 0, rejected 0" in out


def test_replay_render_rebuilds_the_recorded_score(recorded, tmp_path, capsys):
    path, _, _ = recorded
    out = tmp_path / "replay.gif"
    assert replay_main.main([str(path), "--render", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "score matches the recorded summary" in printed
    with Image.open(out) as gif:
        assert gif.n_frames == 41   # reset + 40 steps


def test_replay_render_replays_lost_agents(tmp_path, cfg, capsys):
    path = tmp_path / "lost.mcap"
    _, score = record_episode(path, cfg, lose={10: 0})
    assert score.failures_lost == 1
    assert replay_main.main([str(path), "--render", str(tmp_path / "lost.gif")]) == 0
    assert "score matches" in capsys.readouterr().out


def test_replay_render_of_a_cut_file_says_it_could_not_check(recorded, tmp_path, capsys):
    path, _, _ = recorded
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[3]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: mid_chunk(chunk)])
    assert replay_main.main([str(cut), "--render", str(tmp_path / "cut.gif")]) == 0
    out = capsys.readouterr().out
    assert "score not checked" in out and "t = 0.." in out and "of 40" in out


def test_replay_render_detects_a_score_that_does_not_match(recorded, tmp_path, cfg, capsys):
    path, _, _ = recorded
    bad = tmp_path / "bad.mcap"
    src = read_recording(path)
    with Recorder(bad, topics.all_topics(4)) as rec:
        for topic, data, stamp in src.raw_messages():
            if topic == topics.SUMMARY.name:
                msg = src.summary()
                doc = json.loads(msg.score_json)
                doc["pollen"] += 1.0
                msg.score_json = json.dumps(doc)
                data = msg
            rec.write(topic, data, stamp)
    assert replay_main.main([str(bad), "--render", str(tmp_path / "bad.gif")]) == 1
    assert "score differs" in capsys.readouterr().out


def test_schedule_scales_the_recorded_spacing():
    stamps = [T0, T0 + 10**9, T0 + 3 * 10**9]
    assert replay_main.schedule(stamps, 1.0) == [0.0, 1.0, 3.0]
    assert replay_main.schedule(stamps, 2.0) == [0.0, 0.5, 1.5]
    assert replay_main.schedule(stamps, 0) == [0.0, 0.0, 0.0]
    assert replay_main.schedule([], 1.0) == []


# ---------------------------------------------------------------- play over ROS 2

def _ros_env(offset: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(100 + (os.getpid() * 3 + offset) % 100)
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"   # fast discovery, no /dev/shm files
    return env


@pytest.mark.parametrize("rate,deep", [("0", True), ("0.05", False)])
def test_replay_publishes_every_step_record(recorded, monkeypatch, rate, deep):
    """Replay in another process to a subscriber that is up before it plays
    (--wait-subscribers holds the replay until both topics are matched).

    At rate 0 the 40 steps leave in one burst, longer than the contract's keep-last depth,
    so the subscriber takes a deeper queue (depth is no part of QoS matching); at a rate
    near real time (20 ms a step here) the contract's own QoS gets every message.
    """
    path, counts, _ = recorded
    env = _ros_env(0 if deep else 2)
    for key in ("ROS_DOMAIN_ID", "FASTDDS_BUILTIN_TRANSPORTS"):
        monkeypatch.setenv(key, env[key])   # read by rclpy.init
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    proc = None
    got: dict[str, list] = {topics.STEPS.name: [], topics.SUMMARY.name: []}
    try:
        node = rclpy.create_node("test_replay_listener", context=context)
        for topic in (topics.STEPS, topics.SUMMARY):
            qos = topic.qos
            if deep and topic is topics.STEPS:
                qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
            node.create_subscription(topic.msg_class(), topic.name,
                                     lambda m, name=topic.name: got[name].append(m), qos)
        executor.add_node(node)
        proc = subprocess.Popen(
            [sys.executable, "-m", "bee_sim.ros.replay_main", str(path), "--rate", rate,
             "--topics", topics.STEPS.name, topics.SUMMARY.name, "--wait-subscribers", "8"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 15
        steps, summary = topics.STEPS.name, topics.SUMMARY.name
        while time.monotonic() < deadline and (len(got[steps]) < counts[steps]
                                               or not got[summary]):
            executor.spin_once(timeout_sec=0.05)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    assert proc.returncode == 0, err
    assert [m.step for m in got[topics.STEPS.name]] == list(range(counts[topics.STEPS.name]))
    assert got[topics.SUMMARY.name][0].seed == SEED
    assert "published 41 messages on 2 topics" in err


def test_replay_stops_quietly_on_ctrl_c(recorded):
    path, _, _ = recorded
    proc = subprocess.Popen(
        [sys.executable, "-m", "bee_sim.ros.replay_main", str(path), "--rate", "0.01"],
        env=_ros_env(1), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()          # it is playing (4 s at this rate)
        assert first.startswith("replay: playing 142 messages"), first
        time.sleep(0.3)
        began = time.monotonic()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=10)
        assert time.monotonic() - began < 2
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "published" not in err


def test_replay_errors_are_one_line(recorded, capsys):
    path, _, _ = recorded
    assert replay_main.main([str(path), "--topics", "/nope", "--rate", "0"]) == 2
    assert capsys.readouterr().err.strip() == f"replay: {path}: no topic /nope in the recording"
    assert replay_main.main([str(path), "--render", "out.png"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
