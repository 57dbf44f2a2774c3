"""Recordings as rosbag2 bags: the layout, an independent reader (rosbags), a file that was cut
against one that is corrupt inside, and `recover` of a recorder killed for real.

Recordings are made in process (recording_helpers.record_episode); damage is done to real
files with real bytes (a cut, a flipped bit, a SIGKILLed writer), never simulated.
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("mcap")
pytest.importorskip("rosbags")

import yaml
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from rclpy.serialization import deserialize_message
from recording_helpers import (
    ROOT,
    SEED,
    chunk_indexes,
    mcap_file,
    mid_chunk,
    record_episode,
    sequence,
    step_numbers,
)
from rosbags.highlevel import AnyReader, AnyReaderError

from bee_interfaces.msg import StepRecord
from bee_sim.config import load_config
from bee_sim.ros import inspect_main, recover_main, topics
from bee_sim.ros.bag import BagError, check_bag_path
from bee_sim.ros.record_hook import RecordHook
from bee_sim.ros.recording import Recorder, RecordingError, qos_to_yaml, read_recording


@pytest.fixture(scope="module")
def cfg():
    return load_config("tiny")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    bag = tmp_path_factory.mktemp("bag") / "run"
    counts, score = record_episode(bag, cfg)
    return bag, counts, score


def metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def rosbags_counts(bag: Path) -> Counter:
    """Every message of every topic, deserialised by rosbags from the bag's own schemas."""
    counts: Counter = Counter()
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages(connections=reader.connections):
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] += 1
    return counts


def rosbags_steps(bag: Path) -> list[int]:
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == topics.STEPS.name]
        return [reader.deserialize(raw, c.msgtype).step
                for c, _, raw in reader.messages(connections=wanted)]


def copy_bag(bag: Path, dst: Path, data: bytes | None = None) -> Path:
    """A copy of `bag` named `dst`, its MCAP file replaced by `data` if given."""
    dst.mkdir()
    shutil.copy(bag / "metadata.yaml", dst / "metadata.yaml")
    info = metadata(dst)
    name = info["relative_file_paths"][0]
    (dst / name).write_bytes(mcap_file(bag).read_bytes() if data is None else data)
    return dst


def flip(data: bytes, offset: int, bit: int = 0x10) -> bytes:
    return data[:offset] + bytes([data[offset] ^ bit]) + data[offset + 1:]


def garble(data: bytes, offset: int, n: int = 8) -> bytes:
    """`n` bytes complemented from `offset`: damage a chunk's compressed records for sure.
    One flipped bit is not: about one recording in six has a bit in the middle of a zstd
    stream that decodes to the same records (an unused bit of an entropy table), so its
    CRC holds and nothing is corrupt."""
    return data[:offset] + bytes(b ^ 0xFF for b in data[offset:offset + n]) + data[offset + n:]


def inspect_state(path: Path, capsys) -> str:
    assert inspect_main.main([str(path)]) == 0
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("state:")]
    return line


# ---------------------------------------------------------------- the bag

def test_the_bag_holds_rosbag2s_metadata_yaml(recorded):
    bag, counts, _ = recorded
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.mcap"]
    info = metadata(bag)
    assert (info["version"], info["storage_identifier"], info["ros_distro"]) == (9, "mcap",
                                                                                 "jazzy")
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["message_count"] == sum(counts.values())
    rec = read_recording(bag)
    assert info["starting_time"]["nanoseconds_since_epoch"] == rec.start_ns
    assert info["duration"]["nanoseconds"] == rec.duration_ns > 0
    listed = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {t["topic_metadata"]["name"] for t in listed.values()} == {
        t.name for t in topics.all_topics(4)}
    assert {name: t["message_count"] for name, t in listed.items() if t["message_count"]} \
        == counts
    steps = listed[topics.STEPS.name]["topic_metadata"]
    assert steps["type"] == topics.STEPS.type and steps["serialization_format"] == "cdr"
    assert steps["offered_qos_profiles"] == yaml.safe_load(qos_to_yaml(topics.STEPS.qos))
    assert steps["type_description_hash"].startswith("RIHS01_")
    assert info["files"] == [{"path": "run_0.mcap", "starting_time": info["starting_time"],
                              "duration": info["duration"],
                              "message_count": info["message_count"]}]


def test_metadata_yaml_is_there_from_the_start_and_final_at_close(tmp_path):
    bag = tmp_path / "open"
    rec = Recorder(bag, topics.all_topics(2))
    try:
        at_open = metadata(bag)       # a crash from here on still leaves a bag
        assert at_open["relative_file_paths"] == ["open_0.mcap"]
        assert at_open["message_count"] == 0
        assert len(at_open["topics_with_message_count"]) == len(topics.all_topics(2))
        rec.write(topics.HELLO.name, topics.HELLO.msg_class()(), 5)
        rec.write(topics.HELLO.name, topics.HELLO.msg_class()(), 7)
    finally:
        rec.close()
    final = metadata(bag)
    assert (final["message_count"], final["duration"]["nanoseconds"]) == (2, 2)
    assert final["starting_time"]["nanoseconds_since_epoch"] == 5


def test_rosbags_reads_every_message_of_every_topic(recorded):
    """rosbags' AnyReader opens the bag, builds the bee_interfaces types from the schemas
    stored in the MCAP file (it checks them against the recorded type hashes), and
    deserialises every message."""
    bag, counts, _ = recorded
    assert rosbags_counts(bag) == counts
    assert rosbags_steps(bag) == step_numbers(read_recording(bag)) == list(range(40))


def test_bag_paths_are_directories_and_mcap_is_refused(recorded, tmp_path):
    for path in (tmp_path / "run.mcap", tmp_path / "RUN.MCAP"):
        with pytest.raises(RecordingError) as err:
            Recorder(path, topics.all_topics(1))
        assert "\n" not in str(err.value) and "give its path without .mcap" in str(err.value)
        with pytest.raises(RecordingError):
            RecordHook(path, 1)
        assert not path.exists()
    with pytest.raises(BagError, match="a recording is a bag directory"):  # nothing made
        check_bag_path(tmp_path / "deep" / "run.mcap")
    assert not (tmp_path / "deep").exists()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(RecordingError, match="holds files that are not a bag's"):
        Recorder(other, topics.all_topics(1))
    assert (other / "notes.txt").read_text() == "mine"
    again = copy_bag(recorded[0], tmp_path / "again")      # an older bag is replaced
    Recorder(again, topics.all_topics(1)).close()
    assert metadata(again)["message_count"] == 0
    assert sorted(p.name for p in again.iterdir()) == ["again_0.mcap", "metadata.yaml"]


def test_a_bare_mcap_file_of_an_older_recording_still_reads(recorded, tmp_path, capsys):
    bag, _, _ = recorded
    old = tmp_path / "old.mcap"
    shutil.copy(mcap_file(bag), old)
    rec = read_recording(old)
    assert not rec.is_bag and rec.files == [old]
    assert sequence(rec) == sequence(read_recording(bag))
    assert inspect_state(old, capsys) == "state:     complete"


# ---------------------------------------------------------------- cut or corrupt

def test_a_cut_file_reads_up_to_its_last_whole_chunk(recorded, tmp_path):
    bag, _, _ = recorded
    data = mcap_file(bag).read_bytes()
    full = sequence(read_recording(bag))
    chunks = chunk_indexes(mcap_file(bag))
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
        assert rec.truncated and not rec.corrupt_chunks, cut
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
    assert mid.dropped_bytes == mid_chunk(last) - last.chunk_start_offset
    assert mid.summary() is None


def chunk_messages(bag: Path, index) -> list[tuple[str, int, bytes]]:
    """(topic, stamp, data) of the messages one chunk of a whole file holds, read straight
    from its bytes."""
    raw = mcap_file(bag).read_bytes()
    body = raw[index.chunk_start_offset + 9:index.chunk_start_offset + index.chunk_length]
    with open(mcap_file(bag), "rb") as f:
        channels = make_reader(f).get_summary().channels
    return [(channels[r.channel_id].topic, r.log_time, r.data)
            for r in breakup_chunk(Chunk.read(ReadDataStream(io.BytesIO(body))))
            if isinstance(r, Message)]


@pytest.mark.parametrize("where", ["data", "length"])
def test_a_damaged_chunk_in_the_middle_is_corrupt_not_a_cut(recorded, tmp_path, capsys, where):
    """Damaged bytes in a chunk's compressed records (its CRC fails), or one flipped bit in
    its length prefix (the walk finds the next whole chunk): only that chunk is lost, reading
    goes on after it, and the summary at the end is still read."""
    bag, _, _ = recorded
    data = mcap_file(bag).read_bytes()
    full = read_recording(bag)
    chunks = chunk_indexes(mcap_file(bag))
    hit = chunks[3]
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(garble(data, mid_chunk(hit)) if where == "data"
                    else flip(data, hit.chunk_start_offset + 1 + 6))
    rec = read_recording(bad)
    assert not rec.truncated and rec.summary() is not None
    (corrupt,) = rec.corrupt_chunks
    assert corrupt.offset == hit.chunk_start_offset
    assert corrupt.length == hit.chunk_length if where == "data" else corrupt.length > 0
    lost = chunk_messages(bag, hit)
    lost_steps = [int(deserialize_message(d, StepRecord).step)
                  for t, _, d in lost if t == topics.STEPS.name]
    # everything but that chunk's messages, in order
    got, every = sequence(rec), sequence(full)
    k = next(i for i, (a, b) in enumerate(zip(got, every, strict=False)) if a != b)
    assert every[k:k + len(lost)] == [(t, stamp) for t, stamp, _ in lost]
    assert got == every[:k] + every[k + len(lost):]
    assert lost_steps and corrupt.steps == (lost_steps[0], lost_steps[-1])
    assert step_numbers(rec) == [s for s in range(40) if s not in lost_steps]
    line = inspect_state(bad, capsys)
    assert "corrupt: 1 stretch skipped" in line and "truncated" not in line
    assert f"step records {lost_steps[0]}-{lost_steps[-1]} lost" in line


def test_a_cut_file_with_a_corrupt_chunk_is_both(recorded, tmp_path, capsys):
    bag, _, _ = recorded
    data = mcap_file(bag).read_bytes()
    chunks = chunk_indexes(mcap_file(bag))
    damaged = garble(data, mid_chunk(chunks[2]))[:mid_chunk(chunks[-1])]
    path = tmp_path / "both.mcap"
    path.write_bytes(damaged)
    rec = read_recording(path)
    assert rec.truncated and len(rec.corrupt_chunks) == 1
    assert rec.corrupt_chunks[0].offset == chunks[2].chunk_start_offset
    line = inspect_state(path, capsys)
    assert "truncated" in line and "corrupt: 1 stretch skipped" in line and "recover" in line


# ---------------------------------------------------------------- recover

CHILD = """
import sys, time
sys.path.insert(0, {tests!r})
from recording_helpers import record_episode
from bee_sim.config import load_config

def report(t):
    print(t, flush=True)
    if t >= 15:
        time.sleep(0.2)      # slow from here on: the parent kills it mid-run

record_episode({bag!r}, load_config("tiny"), on_step=report)
"""


def _record_and_kill(bag: Path) -> None:
    """A child process records with the Recorder; it is SIGKILLed once it is past step 15."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD.format(tests=str(ROOT / "tests"),
                                                                bag=str(bag))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line or int(line) >= 16:
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read()


def test_recover_makes_a_killed_recording_whole_for_every_reader(tmp_path, capsys):
    """A recorder SIGKILLed mid-run, then `ros2 run bee_sim recover`: rosbags and the mcap
    reader (by its summary) read every message, and every StepRecord the cut file held."""
    bag = tmp_path / "killed"
    _record_and_kill(bag)
    cut = read_recording(bag)
    assert cut.truncated and cut.summary() is None and cut.scenario()[0].seed == SEED
    held = step_numbers(cut)
    assert 0 < len(held) < 40 and held == list(range(len(held)))
    cut_counts = {t: i.count for t, i in cut.topics.items() if i.count}
    original = mcap_file(bag).read_bytes()
    assert metadata(bag)["message_count"] == 0           # as written at open
    with pytest.raises(AnyReaderError):                  # no footer: rosbags refuses it
        rosbags_counts(bag)

    done = subprocess.run(["ros2", "run", "bee_sim", "recover", str(bag)], capture_output=True,
                          text=True, timeout=60, check=False)
    assert done.returncode == 0, done.stderr
    line = done.stdout.strip()
    assert line.startswith(f"recover: {bag}: kept {sum(cut_counts.values())} messages and "
                           f"step records 0-{held[-1]} ({len(held)}); dropped ")
    assert "(a cut end)" in line and f"original kept as {bag}/killed_0.mcap.orig" in line
    assert (bag / "killed_0.mcap.orig").read_bytes() == original

    assert rosbags_counts(bag) == cut_counts
    assert rosbags_steps(bag) == held
    with open(mcap_file(bag), "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == sum(cut_counts.values())
        assert sum(1 for _ in reader.iter_messages()) == sum(cut_counts.values())
    info = metadata(bag)
    assert info["message_count"] == sum(cut_counts.values())
    assert {t["topic_metadata"]["name"]: t["message_count"]
            for t in info["topics_with_message_count"] if t["message_count"]} == cut_counts
    whole = read_recording(bag)
    assert not whole.truncated and sequence(whole) == sequence(cut)

    assert recover_main.main([str(bag)]) == 0              # a second run changes nothing
    assert "already whole" in capsys.readouterr().out


def test_recover_skips_a_corrupt_chunk_and_a_torn_last_one(recorded, tmp_path, capsys):
    bag, _, _ = recorded
    data = mcap_file(bag).read_bytes()
    chunks = chunk_indexes(mcap_file(bag))
    damaged = copy_bag(bag, tmp_path / "damaged",
                       garble(data, mid_chunk(chunks[2]))[:mid_chunk(chunks[-1])])
    before = read_recording(damaged)
    lost = before.corrupt_chunks[0].steps
    assert recover_main.main([str(damaged)]) == 0
    line = capsys.readouterr().out
    assert f"1 corrupt stretch: {before.corrupt_chunks[0].describe()}" in line
    assert f"step records {lost[0]}-{lost[1]} lost" in line
    after = read_recording(damaged)
    assert not after.truncated and not after.corrupt_chunks
    assert sequence(after) == sequence(before)
    assert rosbags_counts(damaged) == Counter(t for t, _ in sequence(before))
    assert metadata(damaged)["message_count"] == len(sequence(before))


def test_recover_errors_are_one_line(recorded, tmp_path, capsys):
    assert recover_main.main([str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    bag, _, _ = recorded
    data = mcap_file(bag).read_bytes()
    cut = copy_bag(bag, tmp_path / "cut", data[:mid_chunk(chunk_indexes(mcap_file(bag))[-1])])
    earlier = cut / "run_0.mcap.orig"          # copy_bag keeps the file name
    earlier.write_bytes(b"an earlier original")
    assert recover_main.main([str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and "move it away first" in err
    assert earlier.read_bytes() == b"an earlier original"
