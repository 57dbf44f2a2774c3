"""`recover RUN`: rewrite a crash-cut or damaged recording so that every MCAP reader opens it.

    recover RUN        # a bag directory, or the bare .mcap file of an older recording

A SIGKILLed recorder leaves an MCAP file with no summary and no footer, maybe with a half-written
last chunk, and the metadata.yaml written when the bag was opened. Readers that go by the
summary (the `mcap` library's reader, rosbags, `ros2 bag`) refuse such a file; bee_sim's own
reader does not (bee_sim.ros.mcap_scan). `recover` writes again what that reader reads: every
whole chunk, without corrupt stretches in the middle, then a summary and a footer. The rewrite
goes to a temporary file that is renamed over the original, so the path always holds a whole
file, and the original stays beside it as `<name>.mcap.orig`. metadata.yaml is rewritten with
the true counts. One line says what was kept and what was dropped; a recording that is already
whole is left as it is. Errors are one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rclpy.serialization import deserialize_message

from . import topics as contract
from .bag import TopicCount, bag_info, read_metadata, write_metadata
from .recording import McapOut, Recording, RecordingError, read_recording

__all__ = ["RecoverError", "Recovered", "main", "recover"]


class RecoverError(Exception):
    """A recording that cannot be recovered here; the message is one line."""


@dataclass
class Recovered:
    """What `recover` did to one recording."""
    path: Path
    messages: int              # messages in the recording now
    steps: list[int]           # the step numbers of its StepRecords, in order
    dropped_bytes: int         # not carried over: a cut end and corrupt stretches
    cut: bool                  # the file ended early
    corrupt: list[str]         # the corrupt stretches skipped, described
    originals: list[Path]      # where the originals were kept (none if nothing was rewritten)
    metadata_rewritten: bool

    def line(self) -> str:
        """The one line `recover` prints."""
        steps = (f"step records {self.steps[0]}-{self.steps[-1]} ({len(self.steps)})"
                 if self.steps else "no step records")
        if not self.originals:
            meta = "; metadata.yaml brought up to date" if self.metadata_rewritten else ""
            return (f"recover: {self.path}: already whole ({self.messages} messages, {steps}); "
                    f"nothing rewritten{meta}")
        why = ["a cut end"] if self.cut else []
        if self.corrupt:
            n = len(self.corrupt)
            why.append(f"{n} corrupt stretch{'es' if n > 1 else ''}: {'; '.join(self.corrupt)}")
        meta = "; metadata.yaml rewritten" if self.metadata_rewritten else ""
        return (f"recover: {self.path}: kept {self.messages} messages and {steps}; dropped "
                f"{self.dropped_bytes} bytes ({', '.join(why)}); original kept as "
                f"{', '.join(str(p) for p in self.originals)}{meta}")


def _orig(file: Path) -> Path:
    return file.with_name(file.name + ".orig")


def _keep_original(file: Path) -> Path:
    """A second name for the original (a hard link, or a copy where links do not work)."""
    orig = _orig(file)
    try:
        os.link(file, orig)
    except OSError:
        shutil.copy2(file, orig)
    return orig


def _rewrite(rec: Recording, index: int) -> None:
    """Write file `index` of `rec` again, whole, through a temporary file renamed over it."""
    file, scan = rec.files[index], rec.scans[index]
    tmp = file.with_name(file.name + ".recover.tmp")
    out = McapOut(tmp)
    try:
        ids = {}
        for cid, ch in sorted(scan.channels.items()):
            schema = scan.schemas.get(ch.schema_id)
            ids[cid] = out.add_channel(
                ch.topic, schema.name if schema else "", schema.data if schema else b"",
                dict(ch.metadata), schema.encoding if schema else "", ch.message_encoding)
        for f, _, m in rec.file_messages():
            if f == file and m.channel_id in ids:
                out.write(ids[m.channel_id], m.data, m.log_time, m.publish_time, m.sequence)
        out.finish(name=file.name)
    except BaseException:
        out.abandon()
        tmp.unlink(missing_ok=True)
        raise
    _keep_original(file)
    os.replace(tmp, file)


def _info(rec: Recording) -> dict:
    """metadata.yaml's contents for a one-file bag, from what the reader read."""
    scan = rec.scans[0]
    counts = {}
    for c in scan.channels.values():
        counts.setdefault(c.topic, c)
    return bag_info(rec.files[0].name, [
        TopicCount(topic, rec.topics[topic].type, c.metadata.get("offered_qos_profiles", ""),
                   c.metadata.get("topic_type_hash", ""), rec.topics[topic].count)
        for topic, c in counts.items()], rec.start_ns, rec.end_ns)


def _steps(rec: Recording) -> list[int]:
    cls = contract.STEPS.msg_class()
    return [int(deserialize_message(data, cls).step)
            for _, data, _ in rec.raw_messages([contract.STEPS.name])]


def recover(path: str | os.PathLike) -> Recovered:
    """Rewrite the recording at `path` whole if it is cut or corrupt (see the module
    docstring); raises RecoverError or RecordingError (one line) if it cannot."""
    rec = read_recording(path)
    broken = [k for k, s in enumerate(rec.scans) if s.truncated or s.damage]
    if rec.is_bag and len(rec.files) > 1 and broken:
        raise RecoverError(f"{rec.path}: a bag of {len(rec.files)} files; recover rewrites "
                           "one-file bags, as the recorder writes them")
    taken = [_orig(rec.files[k]) for k in broken if _orig(rec.files[k]).exists()]
    if taken:
        raise RecoverError(f"{taken[0]}: exists (an earlier recover's?); move it away first")
    before = rec
    for k in broken:
        _rewrite(rec, k)
    if broken:
        rec = read_recording(path)
    rewritten = False
    if rec.is_bag and len(rec.files) == 1:
        info = _info(rec)
        if read_metadata(rec.path) != info:
            write_metadata(rec.path, info)
            rewritten = True
    return Recovered(
        path=rec.path, messages=rec.message_count, steps=_steps(rec),
        dropped_bytes=sum(s.dropped + sum(d.length for d in s.damage) for s in before.scans),
        cut=before.truncated, corrupt=[c.describe() for c in before.corrupt_chunks],
        originals=[_orig(before.files[k]) for k in broken], metadata_rewritten=rewritten)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="recover", description=__doc__.splitlines()[0])
    parser.add_argument("recording", help="a bag directory (or an older .mcap file) written "
                                          "by the bee_sim recorder")
    args = parser.parse_args(argv)
    try:
        print(recover(args.recording).line())
    except (RecordingError, RecoverError) as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"recover: {args.recording}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
