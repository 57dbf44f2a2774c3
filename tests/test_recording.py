"""Recordings: the bag the recorder writes, the tolerant reader, `inspect` and `replay`.

The recordings are what a run of the service writes, made in process by
recording_helpers.record_episode, so these tests need no world node. tests/test_bags.py has
the bag layout as rosbag2 and rosbags see it, corruption against truncation, and `recover`.
ROS traffic uses a domain of its own and UDP only (no /dev/shm).
"""

from __future__ import annotations

import json
import re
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
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from recording_helpers import (
    DT,
    SEED,
    T0,
    chunk_indexes,
    mcap_file,
    mid_chunk,
    record_episode,
)
from ros_helpers import ros_env

from bee_interfaces.msg import StepRecord
from bee_sim.config import load_config
from bee_sim.core import generate
from bee_sim.episode import run_episode
from bee_sim.policies import make_policy
from bee_sim.ros import inspect_main, replay_main, topics
from bee_sim.ros.convert import scenario_to_msg
from bee_sim.ros.recorded_run import load_run
from bee_sim.ros.recording import (
    Recorder,
    RecordingError,
    contract_topic,
    qos_from_yaml,
    qos_to_yaml,
    read_recording,
)


@pytest.fixture(scope="module")
def cfg():
    return load_config("tiny")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    path = tmp_path_factory.mktemp("rec") / "run"
    counts, score = record_episode(path, cfg)
    return path, counts, score


# ---------------------------------------------------------------- the file

def test_the_helper_plays_the_same_episode_as_run_episode(recorded, cfg):
    _, counts, score = recorded
    expected = run_episode(cfg, make_policy("greedy", cfg, SEED), seed=SEED).score
    assert score == expected
    assert score.orphans_adopted > 0 and counts[topics.FAILURES.name] > 0


def test_plain_mcap_readers_see_a_rosbag2_style_file(recorded):
    bag, counts, _ = recorded
    path = mcap_file(bag)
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
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        by_topic = {c.topic: c for c in summary.channels.values()}
        scenario_schema = summary.schemas[by_topic[topics.SCENARIO.name].schema_id]
        text = scenario_schema.data.decode()
        assert text.startswith("# Everything an episode")
        assert "=" * 80 + "\nMSG: bee_interfaces/Flower\n" in text
        assert "durability: transient_local" in by_topic[topics.SCENARIO.name].metadata[
            "offered_qos_profiles"]
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        bag_info = yaml.safe_load(meta.metadata["serialized_metadata"])
        assert bag_info["message_count"] == sum(counts.values())

    decoded = Counter(m.channel.topic for m in read_ros2_messages(str(path)))
    assert decoded == counts
    steps = [m.ros_msg for m in read_ros2_messages(str(path), topics=[topics.STEPS.name])]
    assert [s.step for s in steps] == list(range(40))


def test_qos_yaml_is_rosbag2s_and_reads_back():
    (profile,) = yaml.safe_load(qos_to_yaml(topics.LOCKSTEP))
    assert profile == {
        "history": "keep_last", "depth": 100, "reliability": "reliable",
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
    assert not rec.truncated and not rec.corrupt_chunks and rec.state() == "complete"
    assert rec.is_bag and rec.files == [mcap_file(path)]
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
    path = tmp_path / "old"
    with Recorder(path, topics.all_topics(cfg.env.bees)) as rec:
        rec.write(topics.SCENARIO.name, msg, T0)
    got, got_cfg, recorded = load_run(str(path))
    assert got.to_dict() == scenario.to_dict() and got_cfg.to_dict() == cfg.to_dict()
    assert recorded is None   # cut before its summary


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
    no_bag = tmp_path / "no_bag"
    no_bag.mkdir()
    lost_file = tmp_path / "lost_file"
    lost_file.mkdir()
    (lost_file / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": {
        "version": 9, "storage_identifier": "mcap",
        "relative_file_paths": ["lost_file_0.mcap"]}}))
    return [rnd, js, other, empty, no_bag, lost_file, tmp_path / "missing"]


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
    with pytest.raises(RecordingError, match=re.escape("not a bag: no metadata.yaml and no")):
        read_recording(tmp_path / "no_bag")
    with pytest.raises(RecordingError, match=re.escape("lists lost_file_0.mcap, which is")):
        read_recording(tmp_path / "lost_file")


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
    path = tmp_path / "lost"
    _, score = record_episode(path, cfg, lose={10: 0})
    assert score.failures_lost == 1
    assert replay_main.main([str(path), "--render", str(tmp_path / "lost.gif")]) == 0
    assert "score matches" in capsys.readouterr().out


def test_replay_render_of_a_cut_file_says_it_could_not_check(recorded, tmp_path, capsys):
    path, _, _ = recorded
    chunk = chunk_indexes(mcap_file(path))[3]
    cut = tmp_path / "cut.mcap"     # a bare file, as recordings were before bags
    cut.write_bytes(mcap_file(path).read_bytes()[: mid_chunk(chunk)])
    assert replay_main.main([str(cut), "--render", str(tmp_path / "cut.gif")]) == 0
    out = capsys.readouterr().out
    assert "score not checked" in out and "t = 0.." in out and "of 40" in out


def test_replay_render_detects_a_score_that_does_not_match(recorded, tmp_path, cfg, capsys):
    path, _, _ = recorded
    bad = tmp_path / "bad"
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

def _listen(bag: Path, qos: dict[str, QoSProfile], expected: dict[str, int], *args: str,
            monkeypatch) -> tuple[dict[str, list], int, str]:
    """Subscribe to `qos`'s topics in this process, replay `bag` in another one (its
    --wait-subscribers holds it until they are matched), and take messages until `expected`
    counts have come or 15 s have passed; returns (messages per topic, exit status, stderr)."""
    env = ros_env()
    for key in ("ROS_DOMAIN_ID", "FASTDDS_BUILTIN_TRANSPORTS"):
        monkeypatch.setenv(key, env[key])   # read by rclpy.init
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    got: dict[str, list] = {name: [] for name in qos}
    proc = None
    try:
        node = rclpy.create_node("test_replay_listener", context=context)
        for name, profile in qos.items():
            node.create_subscription(contract_topic(name).msg_class(), name,
                                     lambda m, name=name: got[name].append(m), profile)
        executor.add_node(node)
        proc = subprocess.Popen(
            [sys.executable, "-m", "bee_sim.ros.replay_main", str(bag), *args,
             "--wait-subscribers", "8"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and any(len(got[t]) < n for t, n in expected.items()):
            executor.spin_once(timeout_sec=0.05)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    return got, proc.returncode, err


@pytest.mark.parametrize("rate", ["0", "0.05"])
def test_replay_publishes_every_step_record(recorded, monkeypatch, rate):
    """The contract's own QoS gets every step record, in a burst (rate 0) and near real
    time (20 ms a step here)."""
    path, counts, _ = recorded
    steps, summary = topics.STEPS.name, topics.SUMMARY.name
    got, code, err = _listen(path, {steps: topics.STEPS.qos, summary: topics.SUMMARY.qos},
                             {steps: counts[steps], summary: 1}, "--rate", rate,
                             "--topics", steps, summary, monkeypatch=monkeypatch)
    assert code == 0, err
    assert [m.step for m in got[steps]] == list(range(counts[steps]))
    assert got[summary][0].seed == SEED
    assert "published 41 messages on 2 topics" in err and "warning" not in err


def test_replay_at_rate_0_delivers_every_message(cfg, tmp_path, monkeypatch):
    """A 300-step run (about 1,000 messages, 300 on each observation topic, whose contract
    queue keeps 100) played as fast as possible, to a subscriber with the contract's own
    QoS on every topic: it receives every message of each, in order (replay before it paced
    on acknowledgements delivered about half)."""
    bag = tmp_path / "long"
    counts, _ = record_episode(bag, cfg.replace(**{"env.horizon": 300}))
    got, code, err = _listen(bag, {t: contract_topic(t).qos for t in counts}, counts,
                             "--rate", "0", monkeypatch=monkeypatch)
    assert code == 0, err
    assert {t: len(got[t]) for t in counts} == counts
    steps = [m.step for m in got[topics.STEPS.name]]
    assert steps == list(range(len(steps)))
    observed = [m.step for m in got[topics.observation(0).name]]
    assert observed == sorted(observed) and len(observed) > 2 * topics.LOCKSTEP.depth
    assert f"published {sum(counts.values())} messages" in err
    assert "warning" not in err


def test_replay_names_the_messages_nobody_heard(recorded):
    path, counts, _ = recorded
    failures = topics.FAILURES.name
    proc = subprocess.run(
        [sys.executable, "-m", "bee_sim.ros.replay_main", str(path), "--rate", "0",
         "--topics", failures], env=ros_env(), capture_output=True, text=True, timeout=60,
        check=False)
    assert proc.returncode == 0, proc.stderr
    assert (f"replay: warning: {counts[failures]} messages went out with no subscriber on "
            f"their topic: {failures} ({counts[failures]})") in proc.stderr.splitlines()


def test_replay_stops_quietly_on_ctrl_c(recorded):
    path, _, _ = recorded
    proc = subprocess.Popen(
        [sys.executable, "-m", "bee_sim.ros.replay_main", str(path), "--rate", "0.01"],
        env=ros_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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


def test_a_ctrl_c_inside_a_write_waits_for_its_end_and_the_bag_keeps_every_message(tmp_path):
    """The world records what it hears in its callbacks; a Ctrl-C that lands inside the MCAP
    writer waits for the write's end (a held block), so the bag keeps the message and stays
    whole, and the summary written after it is in it. Here SIGINT lands inside every write."""
    bag = tmp_path / "bag"
    interrupted = f"""
import os, signal
from pathlib import Path
from bee_interfaces.msg import EpisodeSummary, StepRecord
from bee_sim.ros import recording, topics
from bee_sim.ros.node_util import interrupt_on_sigint_and_sigterm
from bee_sim.ros.record_hook import RecordHook
write = recording.McapOut.write
def write_interrupted(self, *args, **kwargs):
    os.kill(os.getpid(), signal.SIGINT)   # the handler runs at the next bytecode: in here
    return write(self, *args, **kwargs)
recording.McapOut.write = write_interrupted
interrupt_on_sigint_and_sigterm()
hook = RecordHook(Path({str(bag)!r}), 2)
cut = 0
for msg in [*(StepRecord(step=t, actions=[0, 1]) for t in range(3000)), EpisodeSummary(steps=3000)]:
    try:
        hook(topics.SUMMARY.name if isinstance(msg, EpisodeSummary) else topics.STEPS.name, msg)
    except KeyboardInterrupt:
        cut += 1
hook.close()
print(cut)
"""
    out = subprocess.run([sys.executable, "-c", interrupted], env=ros_env(), check=False,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert int(out.stdout) == 3001, "every write was interrupted"
    rec = read_recording(bag)
    assert not rec.truncated and not rec.corrupt_chunks, rec.state()
    assert rec.topics[topics.STEPS.name].count == 3000     # each interrupted write completed
    assert rec.summary() is not None and rec.summary().steps == 3000
