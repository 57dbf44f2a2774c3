"""Episode recordings as rosbag2-compatible MCAP files, and a reader that survives a crash.

`Recorder` writes what `ros2 bag record -s mcap` would: profile "ros2", one "ros2msg" schema
per type (the .msg text with its dependencies appended), "cdr" channels carrying the topic's
offered QoS as rosbag2's YAML, and rclpy's own CDR bytes. Chunks are small and go straight to
the OS when they close, and the scenario and the summary close their chunk at once, so a
SIGKILLed run keeps its scenario and every finished chunk.

`read_recording` walks the file record by record with each record's length prefix, so a cut
file is read up to its last whole chunk (`truncated=True`) instead of failing; a file that is
not a bee_sim recording raises `RecordingError` with one line that names it.
"""

from __future__ import annotations

import io
import os
import re
import struct
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Schema
from mcap.stream_reader import MAGIC_SIZE, breakup_chunk
from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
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
from .convert import scenario_from_msg
from .topics import Topic

__all__ = [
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


_PER_BEE = re.compile(rf"^{re.escape(contract.PREFIX)}/bee_(\d+)/(observation|action)$")
_SHARED = {t.name: t for t in contract.all_topics(0)}


def contract_topic(name: str) -> Topic | None:
    """The contract's Topic for a recorded topic name, or None if it is not one of ours."""
    if name in _SHARED:
        return _SHARED[name]
    m = _PER_BEE.match(name)
    if m:
        return getattr(contract, m.group(2))(int(m.group(1)))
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

    def close(self) -> None:
        self._raw.close()


class Recorder:
    """Writes messages of the given topics to one MCAP file; thread-safe.

    `write(topic, msg)` takes a message object or CDR bytes (e.g. from a raw subscription).
    The scenario and the summary close their chunk at once (see the module docstring).
    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[Topic],
                 chunk_size: int = 64 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _WriteThrough(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=CompressionType.ZSTD)
        self._writer.start(profile=Profile.ROS2, library=LIBRARY)
        self._lock = threading.Lock()
        self._closed = False
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        schemas: dict[str, int] = {}
        for topic in topics:
            if topic.name in self._channels:
                continue
            if topic.type not in schemas:
                schemas[topic.type] = self._writer.register_schema(
                    name=topic.type, encoding=SchemaEncoding.ROS2,
                    data=ros2msg_definition(topic.type).encode())
            self._channels[topic.name] = self._writer.register_channel(
                topic=topic.name, message_encoding=MessageEncoding.CDR,
                schema_id=schemas[topic.type],
                metadata={"offered_qos_profiles": qos_to_yaml(topic.qos)})
            self._sequence[topic.name] = 0
        self._flush_after = _FLUSH_AFTER & set(self._channels)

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
            self._writer.add_message(channel_id=self._channels[topic_name], log_time=stamp,
                                     publish_time=stamp, data=data,
                                     sequence=self._sequence[topic_name])
            self._sequence[topic_name] += 1
            if topic_name in self._flush_after:
                self._writer.flush()

    def flush(self) -> None:
        """Close the open chunk now, so what was written survives a crash."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------- reading

class TopicInfo(NamedTuple):
    type: str
    count: int


@dataclass
class _Scan:
    """What one pass over the file found."""
    profile: str | None = None
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    truncated: bool = False


def _records(path: Path, scan: _Scan) -> Iterator[Message]:
    """Messages of the file in order; schemas, channels and whether the file was cut go to
    `scan`. Each record is read only once its whole length is there and a chunk only if its
    CRC holds, so a cut (or a torn last chunk) ends the walk cleanly."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(MAGIC_SIZE) != MCAP0_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file")
        while True:
            head = f.read(9)
            if len(head) < 9:
                scan.truncated = True
                return
            opcode, length = struct.unpack("<BQ", head)
            if length > size - f.tell():
                scan.truncated = True
                return
            body = f.read(length)
            stream = ReadDataStream(io.BytesIO(body))
            try:
                if opcode == Opcode.HEADER:
                    scan.profile = Header.read(stream).profile
                elif opcode == Opcode.FOOTER:
                    Footer.read(stream)
                    scan.truncated = f.read(MAGIC_SIZE) != MCAP0_MAGIC
                    return
                elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                    yield from _take([_read_one(opcode, stream, length)], scan)
                elif opcode == Opcode.CHUNK:
                    records = breakup_chunk(Chunk.read(stream), validate_crc=True)
                    yield from _take(records, scan)
            except RecordingError:
                raise
            except Exception:  # noqa: BLE001 - a damaged record: keep what came before it
                scan.truncated = True
                return


def _read_one(opcode: int, stream: ReadDataStream, length: int) -> Any:
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    return Message.read(stream, length)


def _take(records: list, scan: _Scan) -> Iterator[Message]:
    for r in records:
        if isinstance(r, Schema):
            scan.schemas[r.id] = r
        elif isinstance(r, Channel):
            scan.channels[r.id] = r
        elif isinstance(r, Message):
            yield r


class Recording:
    """A bee_sim recording read with `read_recording`; messages are streamed from the file."""

    def __init__(self, path: Path):
        self.path = path
        scan = _Scan()
        counts: dict[int, int] = {}
        self.start_ns = self.end_ns = 0
        self._scenario_msg = self._summary_msg = None
        first = True
        for m in _records(path, scan):
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
            self.start_ns = m.log_time if first else min(self.start_ns, m.log_time)
            self.end_ns = m.log_time if first else max(self.end_ns, m.log_time)
            first = False
            topic = scan.channels[m.channel_id].topic if m.channel_id in scan.channels else ""
            if topic == contract.SCENARIO.name and self._scenario_msg is None:
                self._scenario_msg = m.data
            elif topic == contract.SUMMARY.name:
                self._summary_msg = m.data
        self._scan = scan
        self.truncated = scan.truncated
        self.profile = scan.profile
        self._channel_types = {c.id: self._type_of(c) for c in scan.channels.values()}
        self.topics: dict[str, TopicInfo] = {}
        for c in scan.channels.values():
            prev = self.topics.get(c.topic, TopicInfo(self._channel_types[c.id], 0))
            self.topics[c.topic] = TopicInfo(prev.type, prev.count + counts.get(c.id, 0))
        if contract.SCENARIO.name not in self.topics:
            hint = " (or it was cut before its first chunk)" if self.truncated else ""
            raise RecordingError(f"{path}: not a bee_sim recording: no "
                                 f"{contract.SCENARIO.name} channel{hint}")

    def _type_of(self, channel: Channel) -> str:
        schema = self._scan.schemas.get(channel.schema_id)
        if schema is not None and schema.name:
            return schema.name
        known = contract_topic(channel.topic)
        return known.type if known else "?"

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns

    @property
    def qos_profiles(self) -> dict[str, str]:
        """topic -> the recorded `offered_qos_profiles` YAML."""
        return {c.topic: c.metadata.get("offered_qos_profiles", "")
                for c in self._scan.channels.values()}

    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, bytes, int]]:
        """(topic, CDR bytes, log_time_ns) in file order, up to the same cut as the scan."""
        wanted = None if topics is None else set(topics)
        scan = _Scan()
        for m in _records(self.path, scan):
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


def read_recording(path: str | os.PathLike) -> Recording:
    """Open a recording; raises RecordingError (one line, naming the file) if it is missing,
    not MCAP, or not a bee_sim recording."""
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: {'not a file' if p.exists() else 'no such file'}")
    try:
        return Recording(p)
    except OSError as exc:
        raise RecordingError(f"{p}: {exc.strerror or exc}") from exc
