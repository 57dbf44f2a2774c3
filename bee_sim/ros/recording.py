"""Episode recordings as rosbag2 bags (MCAP storage), and a reader that survives a crash.

`Recorder` writes what `ros2 bag record -s mcap` (Jazzy) would: a bag directory with
metadata.yaml (bee_sim.ros.bag) and one MCAP file with profile "ros2", one "ros2msg" schema
per type (the .msg text with its dependencies appended), "cdr" channels carrying the topic's
offered QoS as rosbag2's YAML and its type hash, and rclpy's own CDR bytes. Chunks are small
and go straight to the OS when they close, and the scenario and the summary close their chunk
at once, so a SIGKILLed run keeps its scenario and every finished chunk.

`read_recording` opens a bag directory or a bare .mcap file (recordings from before bags) and
walks each file record by record (bee_sim.ros.mcap_scan): a cut file is read up to its last
whole chunk (`truncated`), a corrupt chunk in the middle is skipped and reading goes on after
it (`corrupt_chunks`); a file that is not a bee_sim recording raises `RecordingError` with one
line that names it. docs/recordings.md describes the layout and the guarantees.
"""

from __future__ import annotations

import io
import os
import re
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.records import Channel, Message
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import CompressionType, Writer
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message

from bee_sim.config import Config
from bee_sim.core import Scenario

from . import topics as contract
from .bag import (
    BagError,
    TopicCount,
    bag_files,
    bag_info,
    mcap_name,
    prepare_bag_dir,
    read_metadata,
    type_hash,
    write_metadata,
)
from .convert import scenario_from_msg
from .mcap_scan import Damage, NotMcapError, Scan, walk
from .topics import Topic

__all__ = [
    "CorruptChunk",
    "McapOut",
    "Recorder",
    "Recording",
    "RecordingError",
    "TopicInfo",
    "contract_topic",
    "qos_from_yaml",
    "qos_to_yaml",
    "read_recording",
    "ros2msg_definition",
]

LIBRARY = "bee_sim-recorder"
SEP = "=" * 80
# rmw's RMW_DURATION_INFINITE, which is what rosbag2 records for an unset duration
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
# written once per run and needed to read the rest: each closes its chunk at once
_FLUSH_AFTER = {contract.SCENARIO.name, contract.SUMMARY.name}
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
               "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"}


class RecordingError(Exception):
    """A file that cannot be read as a bee_sim recording; the message is one line."""


# ---------------------------------------------------------------- schemas and QoS

def _msg_text(pkg_type: str) -> tuple[str, str]:
    pkg, _, name = pkg_type.replace("/msg/", "/").partition("/")
    path = Path(get_package_share_directory(pkg), "msg", name + ".msg")
    return pkg, path.read_text()


def _dependencies(pkg: str, text: str) -> list[str]:
    """The non-primitive field types of a .msg text, as 'pkg/Type'."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        typ = re.sub(r"\[.*\]$", "", line.split()[0])     # T[], T[3], T[<=3]
        typ = re.sub(r"<=\d+$", "", typ)                   # string<=N
        if typ in _PRIMITIVES:
            continue
        if typ == "Header":
            typ = "std_msgs/Header"
        out.append(typ if "/" in typ else f"{pkg}/{typ}")
    return out


@cache
def ros2msg_definition(ros_type: str) -> str:
    """The schema text rosbag2 stores for `ros_type` ("pkg/msg/Type"): its .msg, then each
    dependency (depth first, once) after a line of '=' and "MSG: pkg/Type"."""
    pkg, text = _msg_text(ros_type)
    parts, seen, todo = [text.rstrip("\n")], set(), _dependencies(pkg, text)
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, dtext = _msg_text(dep)
        parts.append(f"{SEP}\nMSG: {dep}\n{dtext.rstrip(chr(10))}")
        todo = _dependencies(dpkg, dtext) + todo
    return "\n".join(parts) + "\n"


def _duration(d: Duration) -> dict[str, int]:
    ns = d.nanoseconds
    if ns <= 0:       # unset: what a DDS endpoint reports, and rosbag2 records, is infinite
        return dict(_INFINITE)
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def qos_to_yaml(qos: QoSProfile) -> str:
    """`offered_qos_profiles` as rosbag2 (Jazzy, metadata version 9) writes it: a YAML list
    with one profile per publisher, policies as rmw's lower-case names."""
    profile = {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _duration(qos.deadline),
        "lifespan": _duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }
    return yaml.safe_dump([profile], sort_keys=False, default_flow_style=False)


def qos_from_yaml(text: str) -> QoSProfile | None:
    """The first profile of an `offered_qos_profiles` string (names or rosbag2's older
    integers), or None if it cannot be read; for topics outside the contract."""
    try:
        p = (yaml.safe_load(text) or [None])[0]
        def policy(enum, key):
            v = p[key]
            return enum(v) if isinstance(v, int) else enum[str(v).upper()]
        def dur(key):
            d = p.get(key) or {}
            ns = int(d.get("sec", 0)) * 10**9 + int(d.get("nsec", 0))
            return Duration() if d == _INFINITE else Duration(nanoseconds=ns)
        history = policy(HistoryPolicy, "history")
        if history not in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
            history = HistoryPolicy.KEEP_LAST
        return QoSProfile(history=history, depth=max(int(p.get("depth") or 10), 1),
                          reliability=policy(ReliabilityPolicy, "reliability"),
                          durability=policy(DurabilityPolicy, "durability"),
                          deadline=dur("deadline"), lifespan=dur("lifespan"),
                          liveliness=policy(LivelinessPolicy, "liveliness"),
                          liveliness_lease_duration=dur("liveliness_lease_duration"))
    except Exception:  # noqa: BLE001 - a foreign string: the caller falls back to a default
        return None


_PER_BEE = re.compile(rf"^{re.escape(contract.PREFIX)}/bee_(\d+)/\w+$")
_SHARED = {t.name: t for t in contract.all_topics(0)}


@cache
def contract_topic(name: str) -> Topic | None:
    """The contract's Topic for a recorded topic name, or None if it is not one of ours."""
    if name in _SHARED:
        return _SHARED[name]
    m = _PER_BEE.match(name)
    if m:
        return next((t for t in contract.per_bee(int(m.group(1))) if t.name == name), None)
    return None


# ---------------------------------------------------------------- writing

class _WriteThrough:
    """A file the MCAP writer sees as a stream; every write reaches the OS at once, so a
    chunk is on disk as soon as the writer closes it (a SIGKILL loses only the open chunk)."""

    def __init__(self, path: Path):
        self._raw = io.FileIO(path, "wb")  # unbuffered; owned here until close()

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            view = view[self._raw.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self) -> None:
        pass

    def sync(self) -> None:
        os.fsync(self._raw.fileno())

    def close(self) -> None:
        self._raw.close()


class McapOut:
    """One MCAP file written as rosbag2's MCAP storage writes it: profile "ros2", "ros2msg"
    schemas, "cdr" channels with `offered_qos_profiles` and `topic_type_hash`, and at the end
    a "rosbag2" metadata record holding the bag's metadata. Not thread-safe (Recorder locks).

    `Recorder` writes through it, and `recover` rewrites a damaged file with it, keeping
    each channel's schema and metadata as they were.
    """

    def __init__(self, path: Path, chunk_size: int = 64 * 1024):
        self.path = path
        self._file = _WriteThrough(path)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[int, TopicCount] = {}
        self._written = False
        self.start_ns = self.end_ns = 0

    def add_channel(self, topic: str, schema_name: str, schema_data: bytes,
                    metadata: dict[str, str], schema_encoding: str = SchemaEncoding.ROS2,
                    message_encoding: str = MessageEncoding.CDR) -> int:
        """Register a channel (and its schema, once); returns its id for `write`."""
        key = (schema_name, schema_encoding, schema_data)
        if key not in self._schemas:
            self._schemas[key] = self._writer.register_schema(
                name=schema_name, encoding=schema_encoding, data=schema_data) \
                if schema_name else 0          # 0: a schemaless channel, as MCAP allows
        cid = self._writer.register_channel(topic=topic, message_encoding=message_encoding,
                                            schema_id=self._schemas[key], metadata=metadata)
        self._channels[cid] = TopicCount(topic, schema_name,
                                         metadata.get("offered_qos_profiles", ""),
                                         metadata.get("topic_type_hash", ""), 0)
        return cid

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int,
              sequence: int) -> None:
        """Add one message; the chunk goes to disk when it is full or on `flush`."""
        self._writer.add_message(channel_id=channel_id, log_time=log_time,
                                 publish_time=publish_time, data=data, sequence=sequence)
        info = self._channels[channel_id]
        self._channels[channel_id] = info._replace(count=info.count + 1)
        first, self._written = not self._written, True
        self.start_ns = log_time if first else min(self.start_ns, log_time)
        self.end_ns = log_time if first else max(self.end_ns, log_time)

    def flush(self) -> None:
        """Close the open chunk now, so what was written survives a crash."""
        self._writer.flush()

    def info(self) -> dict[str, Any]:
        """The bag metadata (`rosbag2_bagfile_information`) of what is written so far."""
        return bag_info(self.path.name, self._channels.values(), self.start_ns, self.end_ns)

    def finish(self, name: str | None = None) -> dict[str, Any]:
        """Write the last chunk, the rosbag2 metadata record, the summary and the footer,
        sync and close; returns the bag metadata. `name`: the file name the metadata gives
        (a rewrite goes to a temporary file that is renamed after)."""
        info = bag_info(name or self.path.name, self._channels.values(), self.start_ns,
                        self.end_ns)
        try:
            self._writer.add_metadata("rosbag2", {
                "serialized_metadata": yaml.safe_dump(info, sort_keys=False),
                "ROS_DISTRO": info["ros_distro"]})
            self._writer.finish()
            self._file.sync()
        finally:
            self._file.close()
        return info

    def abandon(self) -> None:
        """Close the file as it is (a rewrite that failed; the caller removes it)."""
        self._file.close()


def _bag_error(exc: BagError) -> RecordingError:
    return RecordingError(str(exc))


class Recorder:
    """Writes messages of the given topics to a rosbag2 bag directory; thread-safe.

    `path` is the bag directory (bee_sim.ros.bag: `.mcap` is refused, an older bag there is
    replaced); it gets `<name>_0.mcap` and a metadata.yaml, written at once (so a crash-cut
    bag has one: `recover` brings its counts up to date) and again by `close` with the final
    counts. `write(topic, msg)` takes a message object or CDR bytes (e.g. from a raw
    subscription). The scenario and the summary close their chunk at once (see the module
    docstring).
    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[Topic],
                 chunk_size: int = 64 * 1024):
        try:
            self.path = prepare_bag_dir(path)
        except BagError as exc:
            raise _bag_error(exc) from None
        self.mcap_path = self.path / mcap_name(self.path)
        self._out = McapOut(self.mcap_path, chunk_size)
        self._lock = threading.Lock()
        self._closed = False
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        for topic in topics:
            if topic.name in self._channels:
                continue
            self._channels[topic.name] = self._out.add_channel(
                topic.name, topic.type, ros2msg_definition(topic.type).encode(),
                {"offered_qos_profiles": qos_to_yaml(topic.qos),
                 "topic_type_hash": type_hash(topic.type)})
            self._sequence[topic.name] = 0
        self._flush_after = _FLUSH_AFTER & set(self._channels)
        write_metadata(self.path, self._out.info())

    def write(self, topic_name: str, msg: Any, stamp_ns: int | None = None) -> None:
        """Record one message at `stamp_ns` (default: now, in ns since the epoch)."""
        stamp = time.time_ns() if stamp_ns is None else int(stamp_ns)
        data = bytes(msg) if isinstance(msg, (bytes, bytearray, memoryview)) \
            else serialize_message(msg)
        with self._lock:
            if self._closed:
                raise RuntimeError(f"{self.path}: the recorder is closed")
            if topic_name not in self._channels:
                raise KeyError(f"{topic_name} is not one of the recorded topics")
            self._out.write(self._channels[topic_name], data, stamp, stamp,
                            self._sequence[topic_name])
            self._sequence[topic_name] += 1
            if topic_name in self._flush_after:
                self._out.flush()

    def flush(self) -> None:
        """Close the open chunk now, so what was written survives a crash."""
        with self._lock:
            if not self._closed:
                self._out.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, then metadata.yaml with the
        final counts; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            write_metadata(self.path, self._out.finish())

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- reading

class TopicInfo(NamedTuple):
    type: str
    count: int


@dataclass(frozen=True)
class CorruptChunk:
    """A corrupt stretch of a recording that the reader skipped (bee_sim.ros.mcap_scan).

    `steps`: the first and last step whose StepRecord it took with it, judged from the
    StepRecords around it (the last is None when no StepRecord or summary follows it);
    None if it held none.
    """
    file: Path
    offset: int
    length: int
    reason: str
    steps: tuple[int, int | None] | None

    def describe(self) -> str:
        """One phrase: where, why, and which steps went with it."""
        if self.steps is None:
            lost = "no step records lost"
        elif self.steps[1] is None:
            lost = f"step records from {self.steps[0]} on lost"
        elif self.steps[0] == self.steps[1]:
            lost = f"step record {self.steps[0]} lost"
        else:
            lost = f"step records {self.steps[0]}-{self.steps[1]} lost"
        return (f"{self.length} bytes at offset {self.offset} of {self.file.name} "
                f"({self.reason}; {lost})")


def _lost(prev: int, nxt: int | None) -> tuple[int, int | None] | None:
    """The steps between the last StepRecord before a corrupt stretch and the next one."""
    if nxt is None:
        return (prev + 1, None)
    return (prev + 1, nxt - 1) if nxt - 1 >= prev + 1 else None


class Recording:
    """A bee_sim recording read with `read_recording`; messages are streamed from its files.

    `path` is the bag directory (or the bare .mcap file of an older recording), `files` its
    MCAP files in order. `truncated`: a file ends early (a crash cut it; `dropped_bytes` were
    after its last whole record). `corrupt_chunks`: corrupt stretches in the middle that were
    skipped, reading on after each (bee_sim.ros.mcap_scan). `scans`: what the walk found in
    each file (its channels, schemas, how it ended), in the order of `files`.
    """

    def __init__(self, path: Path, files: list[Path], metadata: dict[str, Any] | None = None):
        self.path, self.files, self.metadata = path, files, metadata
        self.start_ns = self.end_ns = 0
        self._scenario_msg = self._summary_msg = None
        self.scans: list[Scan] = []
        self.corrupt_chunks: list[CorruptChunk] = []
        self._damaged: list[tuple[Path, Damage, int]] = []   # awaiting the next step record
        self._last_step, self._stamped = -1, False
        counts = [self._read(file) for file in files]
        summary = self.summary()
        self._settle(None if summary is None else int(summary.steps))
        self.truncated = any(s.truncated for s in self.scans)
        self.dropped_bytes = sum(s.dropped for s in self.scans)
        self.profile = self.scans[0].profile if self.scans else None
        self.topics: dict[str, TopicInfo] = {}
        for scan, per_channel in zip(self.scans, counts, strict=True):
            for c in scan.channels.values():
                prev = self.topics.get(c.topic, TopicInfo(self._type_of(scan, c), 0))
                self.topics[c.topic] = prev._replace(count=prev.count + per_channel.get(c.id, 0))
        if contract.SCENARIO.name not in self.topics:
            hint = " (or it was cut before its first chunk)" if self.truncated else ""
            raise RecordingError(f"{path}: not a bee_sim recording: no "
                                 f"{contract.SCENARIO.name} channel{hint}")

    def _read(self, file: Path) -> dict[int, int]:
        """One pass over one file; returns its message count per channel id."""
        scan, per_channel = Scan(), {}
        self.scans.append(scan)
        for m in walk(file, scan):
            if isinstance(m, Damage):
                self._damaged.append((file, m, self._last_step))
            elif m.channel_id in scan.channels:
                per_channel[m.channel_id] = per_channel.get(m.channel_id, 0) + 1
                self._note(scan.channels[m.channel_id].topic, m)
        return per_channel

    def _note(self, topic: str, m: Message) -> None:
        """Keep what the reader needs of a message: times, scenario, summary, step."""
        stamped, self._stamped = self._stamped, True
        self.start_ns = min(self.start_ns, m.log_time) if stamped else m.log_time
        self.end_ns = max(self.end_ns, m.log_time) if stamped else m.log_time
        if topic == contract.SCENARIO.name and self._scenario_msg is None:
            self._scenario_msg = m.data
        elif topic == contract.SUMMARY.name:
            self._summary_msg = m.data
        elif topic == contract.STEPS.name:
            self._last_step = self._step_of(m.data, self._last_step)
            self._settle(self._last_step)

    @staticmethod
    def _step_of(data: bytes, default: int) -> int:
        try:
            return int(deserialize_message(data, contract.STEPS.msg_class()).step)
        except Exception:  # noqa: BLE001 - a StepRecord of another version: no step known
            return default

    def _settle(self, next_step: int | None) -> None:
        """Give the corrupt stretches seen since the last step record their lost steps."""
        for file, d, prev in self._damaged:
            self.corrupt_chunks.append(CorruptChunk(file, d.offset, d.length, d.reason,
                                                    _lost(prev, next_step)))
        self._damaged.clear()

    @staticmethod
    def _type_of(scan: Scan, channel: Channel) -> str:
        schema = scan.schemas.get(channel.schema_id)
        if schema is not None and schema.name:
            return schema.name
        known = contract_topic(channel.topic)
        return known.type if known else "?"

    @property
    def is_bag(self) -> bool:
        return self.path.is_dir()

    @property
    def message_count(self) -> int:
        return sum(info.count for info in self.topics.values())

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def qos_profiles(self) -> dict[str, str]:
        """topic -> the recorded `offered_qos_profiles` YAML."""
        return {c.topic: c.metadata.get("offered_qos_profiles", "")
                for scan in self.scans for c in scan.channels.values()}

    def file_messages(self) -> Iterator[tuple[Path, Scan, Message]]:
        """(file, its scan, message record) of every message read, in file order: the raw
        records, for rewriting a file (`recover`). The scans are the first pass's, so each
        channel and schema is known before its first message."""
        for file, first_pass in zip(self.files, self.scans, strict=True):
            for m in walk(file, Scan()):
                if isinstance(m, Message):
                    yield file, first_pass, m

    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, bytes, int]]:
        """(topic, CDR bytes, log_time_ns) in file order, skipping what the scan skipped."""
        wanted = None if topics is None else set(topics)
        for _, scan, m in self.file_messages():
            channel = scan.channels.get(m.channel_id)
            if channel is None or channel.message_encoding != MessageEncoding.CDR:
                continue
            if wanted is None or channel.topic in wanted:
                yield channel.topic, m.data, m.log_time

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, Any, int]]:
        """(topic, message object, log_time_ns), deserialized with the contract's classes."""
        for topic, data, stamp in self.raw_messages(topics):
            yield topic, deserialize_message(data, self.msg_class(topic)), stamp

    def msg_class(self, topic: str) -> Any:
        known = contract_topic(topic)
        if known is not None:
            return known.msg_class()
        return contract.msg_class(self.topics[topic].type)

    def scenario(self) -> tuple[Scenario, Config]:
        """(Scenario, Config) of the recorded run, from its first scenario message."""
        if self._scenario_msg is None:
            raise RecordingError(f"{self.path}: the recording has no scenario message")
        msg = deserialize_message(self._scenario_msg, contract.SCENARIO.msg_class())
        try:
            return scenario_from_msg(msg)
        except Exception as exc:  # a bad scenario is the file's fault, whatever broke
            raise RecordingError(f"{self.path}: bad scenario message: "
                                 f"{str(exc).splitlines()[0] if str(exc) else exc!r}") from exc

    def scenario_msg(self) -> Any | None:
        if self._scenario_msg is None:
            return None
        return deserialize_message(self._scenario_msg, contract.SCENARIO.msg_class())

    def summary(self) -> Any | None:
        """The last EpisodeSummary message, or None (the run was cut before it ended)."""
        if self._summary_msg is None:
            return None
        return deserialize_message(self._summary_msg, contract.SUMMARY.msg_class())

    def state(self) -> str:
        """One line: complete, or truncated and/or which corrupt stretches were skipped."""
        parts = []
        if self.truncated:
            parts.append(f"truncated: read up to its last whole chunk ({self.dropped_bytes} "
                         f"bytes after it dropped)")
        if self.corrupt_chunks:
            n = len(self.corrupt_chunks)
            parts.append(f"corrupt: {n} stretch{'es' if n > 1 else ''} skipped, reading on "
                         f"after {'each' if n > 1 else 'it'}: "
                         + "; ".join(c.describe() for c in self.corrupt_chunks))
        return " | ".join(parts) if parts else "complete"


def _files_of(p: Path) -> tuple[list[Path], dict[str, Any] | None]:
    if p.is_dir():
        info = read_metadata(p)
        try:
            return bag_files(p, info), info
        except BagError as exc:
            raise _bag_error(exc) from None
    if p.is_file():
        return [p], None
    raise RecordingError(f"{p}: {'not a file or a directory' if p.exists() else 'no such file'}")


def read_recording(path: str | os.PathLike) -> Recording:
    """Open a recording: a bag directory, or a bare .mcap file (recordings from before bags).
    Raises RecordingError (one line, naming the path) if it is missing, not MCAP, or not a
    bee_sim recording; a file that ends early or is corrupt inside reads as far as it can
    (`Recording.truncated`, `Recording.corrupt_chunks`)."""
    p = Path(path)
    files, info = _files_of(p)
    try:
        return Recording(p, files, info)
    except NotMcapError as exc:
        raise RecordingError(f"{exc}: not an MCAP file") from None
    except OSError as exc:
        raise RecordingError(f"{p}: {exc.strerror or exc}") from exc
