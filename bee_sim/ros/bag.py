"""The rosbag2 bag directory a recording is: where its files go and its metadata.yaml.

A bag is a directory `NAME/` holding `NAME_0.mcap` and `metadata.yaml`, as `ros2 bag record
-s mcap -o NAME` (Jazzy) writes it; metadata.yaml is rosbag2's version 9 (offered QoS as a
YAML list, type description hashes, ros_distro). docs/recordings.md gives the path rules:
a path ending in `.mcap` is refused (a bag is a directory), and an existing directory is
replaced only when it holds nothing but a bag's own files.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

__all__ = ["METADATA", "BagError", "TopicCount", "bag_files", "bag_info", "check_bag_path",
           "mcap_name", "prepare_bag_dir", "read_metadata", "type_hash", "write_metadata"]

METADATA = "metadata.yaml"
VERSION = 9          # what Jazzy's rosbag2 writes
DISTRO = "jazzy"
# the only files `prepare_bag_dir` deletes from a directory it reuses (with metadata.yaml):
# storage files, originals kept by `recover`, and temporary files of an interrupted rewrite
_BAG_SUFFIXES = (".mcap", ".mcap.orig", ".tmp")


class BagError(ValueError):
    """A path that cannot be (or hold) a bag; the message is one line that names it."""


class TopicCount(NamedTuple):
    """One topic of a bag as metadata.yaml lists it."""
    name: str
    type: str
    qos_yaml: str          # the channel's `offered_qos_profiles` string
    type_hash: str         # RIHS01_..., or "" if unknown
    count: int


def mcap_name(bag: Path) -> str:
    """The storage file of a bag, `NAME_0.mcap`, as rosbag2 names its first file."""
    return f"{bag.name}_0.mcap"


def _is_bag_file(p: Path) -> bool:
    return p.is_file() and (p.name == METADATA or p.name.endswith(_BAG_SUFFIXES))


def check_bag_path(path: str | os.PathLike) -> Path:
    """The path as a bag directory to record to, checked but not touched (a command line
    can call it before it starts anything); raises BagError, one line.

    Refused: a path ending in `.mcap` (a bag is a directory, and `out/run.mcap` would be a
    surprising directory name; say `out/run`), an existing file, and an existing directory
    holding anything but a bag's files.
    """
    bag = Path(path)
    if bag.name.lower().endswith(".mcap"):
        raise BagError(f"{bag}: a recording is a bag directory; give its path without "
                       f".mcap (e.g. {bag.with_name(bag.name[:-5])})")
    if bag.exists() and not bag.is_dir():
        raise BagError(f"{bag}: exists and is not a directory")
    if bag.is_dir():
        others = [p.name for p in bag.iterdir() if not _is_bag_file(p)]
        if others:
            raise BagError(f"{bag}: exists and holds files that are not a bag's "
                           f"({', '.join(sorted(others)[:3])}); choose another path")
    return bag


def prepare_bag_dir(path: str | os.PathLike) -> Path:
    """The bag directory to record to (`check_bag_path`), created with its parents and
    empty: an earlier bag there is replaced, as a re-recorded .mcap file was overwritten
    before bags."""
    bag = check_bag_path(path)
    if bag.is_dir():
        for p in bag.iterdir():
            p.unlink()
    bag.mkdir(parents=True, exist_ok=True)
    return bag


@cache
def type_hash(ros_type: str) -> str:
    """The RIHS01 type description hash of "pkg/msg/Type", from the .json rosidl installs
    beside the .msg (what rosbag2 records as type_description_hash); "" if it has none."""
    pkg, _, name = ros_type.replace("/msg/", "/").partition("/")
    try:
        path = Path(get_package_share_directory(pkg), "msg", name + ".json")
        doc = json.loads(path.read_text())
    except (PackageNotFoundError, OSError, ValueError):
        return ""
    for entry in doc.get("type_hashes", []):
        if entry.get("type_name") == ros_type:
            return str(entry.get("hash_string", ""))
    return ""


def bag_info(file_name: str, topics: Iterable[TopicCount], start_ns: int,
             end_ns: int) -> dict[str, Any]:
    """`rosbag2_bagfile_information` of a one-file bag, as rosbag2 (version 9) writes it."""
    topics = list(topics)
    total = sum(t.count for t in topics)
    start = start_ns if total else 0
    duration = max(0, end_ns - start_ns) if total else 0
    return {
        "version": VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {
                "name": t.name, "type": t.type, "serialization_format": "cdr",
                "offered_qos_profiles": yaml.safe_load(t.qos_yaml) or [],
                "type_description_hash": t.type_hash},
             "message_count": t.count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name,
                   "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration},
                   "message_count": total}],
        "custom_data": None,
        "ros_distro": DISTRO,
    }


def write_metadata(bag: Path, info: dict[str, Any]) -> None:
    """Write metadata.yaml atomically (a temporary file renamed over it), so a crash while
    rewriting it leaves the previous one, never half of one."""
    tmp = bag / f".{METADATA}.tmp"
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False,
                          default_flow_style=False)
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, bag / METADATA)


def read_metadata(bag: Path) -> dict[str, Any] | None:
    """The bag's `rosbag2_bagfile_information`, or None if it has no readable metadata.yaml
    (the MCAP files are then found by name: a bag is still readable without it)."""
    try:
        doc = yaml.safe_load((bag / METADATA).read_text())
        info = doc["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
    return info if isinstance(info, dict) else None


def bag_files(bag: Path, info: dict[str, Any] | None) -> list[Path]:
    """The MCAP files of a bag directory, in order: metadata.yaml's relative_file_paths,
    or, without a metadata.yaml, every `*.mcap` in it by name."""
    if info is not None and info.get("relative_file_paths"):
        if info.get("storage_identifier", "mcap") != "mcap":
            raise BagError(f"{bag}: storage {info['storage_identifier']!r} is not MCAP")
        files = [bag / Path(str(name)).name for name in info["relative_file_paths"]]
        missing = [p.name for p in files if not p.is_file()]
        if missing:
            raise BagError(f"{bag}: {METADATA} lists {missing[0]}, which is missing")
        return files
    files = sorted(p for p in bag.iterdir() if p.name.endswith(".mcap") and p.is_file())
    if not files:
        raise BagError(f"{bag}: not a bag: no {METADATA} and no .mcap file")
    return files
