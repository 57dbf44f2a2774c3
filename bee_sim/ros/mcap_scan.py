"""An MCAP file read record by record, telling a file that ends early from one damaged inside.

Every MCAP record is an opcode and a length prefix, and every chunk carries the CRC of its
uncompressed records (`uncompressed_crc`). `walk` follows the length prefixes from the start:

- **truncated**: the file ends inside a record, or before its summary and footer are whole
  (a crash cut it). Everything before is read; the bytes after the last whole record are
  counted in `Scan.dropped`.
- **corrupt**: in the middle, a chunk whose CRC fails or that does not decompress, or a record
  whose opcode or length makes no sense. Only that part is skipped (a `Damage`): a chunk whose
  frame holds by its own fields is skipped by its length; anything else by searching on for
  the next chunk whose CRC holds (or the data section's end), and reading goes on from there.

So a bad spot with no whole chunk after it is a truncation, and one with whole chunks after it
is corruption; a flipped bit costs one chunk, not the rest of the file.
"""

from __future__ import annotations

import io
import mmap
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.stream_reader import CRCValidationError, breakup_chunk
from mcap.writer import MCAP0_MAGIC

__all__ = ["Damage", "NotMcapError", "Scan", "walk"]

_HEAD = struct.Struct("<BQ")                # opcode, length
_CHUNK_HEAD = struct.Struct("<QQQII")       # start, end, uncompressed size, crc, len(compression)
_U64 = struct.Struct("<Q")
_FOOTER_SIZE = 9 + 20 + len(MCAP0_MAGIC)    # footer record and the closing magic
_FOOTER_HEAD = _HEAD.pack(Opcode.FOOTER, 20)
_DATA_END = _HEAD.pack(Opcode.DATA_END, 4)
_OPCODES = frozenset(int(op) for op in Opcode)


class NotMcapError(Exception):
    """The file does not start with the MCAP magic."""


@dataclass(frozen=True)
class Damage:
    """A corrupt stretch of the file that was skipped: `length` bytes from `offset`."""
    offset: int
    length: int
    reason: str


@dataclass
class Scan:
    """What a walk over one file found, besides its messages."""
    size: int = 0
    profile: str | None = None
    library: str | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    truncated: bool = False
    dropped: int = 0                 # bytes at the end after the last whole record
    damage: list[Damage] = field(default_factory=list)


class _BadRecordError(Exception):
    """A record that cannot be read. `framed`: its own length is trustworthy (a chunk
    whose fields agree with it), so the walk can step over it instead of searching."""

    def __init__(self, reason: str, framed: bool):
        super().__init__(reason)
        self.reason, self.framed = reason, framed


def _chunk_records(body: bytes) -> list[Any]:
    """The schema, channel and message records of a chunk's body, CRC checked."""
    if len(body) < _CHUNK_HEAD.size + _U64.size:
        raise _BadRecordError("a chunk too short to hold its header", framed=False)
    start, end, usize, crc, clen = _CHUNK_HEAD.unpack_from(body)
    data_at = _CHUNK_HEAD.size + clen + _U64.size
    if clen > 16 or data_at > len(body):
        raise _BadRecordError("a chunk header that does not parse", framed=False)
    (dlen,) = _U64.unpack_from(body, _CHUNK_HEAD.size + clen)
    if data_at + dlen != len(body):
        raise _BadRecordError("a chunk whose length disagrees with its header", framed=False)
    compression = body[_CHUNK_HEAD.size:_CHUNK_HEAD.size + clen].decode("latin-1")
    chunk = Chunk(compression=compression, data=body[data_at:], message_start_time=start,
                  message_end_time=end, uncompressed_crc=crc, uncompressed_size=usize)
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError:
        raise _BadRecordError("a chunk whose CRC does not match", framed=True) from None
    except Exception:  # noqa: BLE001 - zstd, lz4 or a record parser: the chunk is damaged
        raise _BadRecordError("a chunk that does not decompress or parse", framed=True) from None


def _record(opcode: int, body: bytes, scan: Scan) -> list[Any] | None:
    """The records one top-level record holds ([] for indexes and the like); None at the
    end of the data (DataEnd or Footer). Raises _BadRecordError."""
    if opcode == Opcode.CHUNK:
        return _chunk_records(body)
    if opcode in (Opcode.DATA_END, Opcode.FOOTER):
        return None
    if opcode == Opcode.MESSAGE_INDEX:
        if len(body) < 6 or 6 + struct.unpack_from("<I", body, 2)[0] != len(body):
            raise _BadRecordError("a message index whose length disagrees with it", framed=False)
        return []
    if opcode not in (Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
        return []   # attachments, metadata, summary records: nothing a reader here needs
    stream = ReadDataStream(io.BytesIO(body))
    try:
        if opcode == Opcode.HEADER:
            header = Header.read(stream)
            scan.profile, scan.library = header.profile, header.library
            return []
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        return [Message.read(stream, len(body))]
    except Exception:  # noqa: BLE001 - any parser error: the record is damaged
        raise _BadRecordError("a record that does not parse", framed=False) from None


def _summary_start(mm: mmap.mmap, size: int) -> int | None:
    """Where the summary starts by a whole footer at the end of the file; None if the file
    does not end with one (it was cut)."""
    if size < len(MCAP0_MAGIC) + _FOOTER_SIZE:
        return None
    tail = mm[size - _FOOTER_SIZE:size]
    if tail[:9] != _FOOTER_HEAD or tail[-len(MCAP0_MAGIC):] != MCAP0_MAGIC:
        return None
    return _U64.unpack_from(tail, 9)[0]


def _next_chunk(mm: mmap.mmap, start: int, size: int) -> int | None:
    """The offset of the next chunk at or after `start` that reads whole (CRC included)."""
    p = start
    while (p := mm.find(bytes([Opcode.CHUNK]), p, size - 9)) >= 0:
        (length,) = _U64.unpack_from(mm, p + 1)
        if length <= size - p - 9:
            try:
                _chunk_records(mm[p + 9:p + 9 + length])
                return p
            except _BadRecordError:
                pass
        p += 1
    return None


def _resync(mm: mmap.mmap, start: int, size: int, summary_start: int | None) -> int | None:
    """Where reading can go on after a bad spot: the next whole chunk, or the DataEnd record
    that the footer's summary offset confirms, whichever comes first; None if neither."""
    chunk = _next_chunk(mm, start, size)
    if summary_start is not None:
        expected = (summary_start or size - _FOOTER_SIZE) - len(_DATA_END) - 4
        end = size if chunk is None else chunk
        if start <= expected < end and mm[expected:expected + 9] == _DATA_END:
            return expected
    return chunk


def walk(path: Path, scan: Scan) -> Iterator[Message | Damage]:
    """The messages of an MCAP file in file order, with a `Damage` where a corrupt stretch
    was skipped. Schemas, channels, the header and how the file ended go to `scan`."""
    with open(path, "rb") as f:
        scan.size = os.fstat(f.fileno()).st_size
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise NotMcapError(str(path))
        if scan.size == len(MCAP0_MAGIC):
            scan.truncated = True
            return
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            yield from _walk(mm, scan)


def _walk(mm: mmap.mmap, scan: Scan) -> Iterator[Message | Damage]:
    size, pos = scan.size, len(MCAP0_MAGIC)
    summary_start = _summary_start(mm, size)
    while True:
        if pos >= size:                       # ended without a DataEnd: cut at a record end
            scan.truncated = True
            return
        records, reason, end = None, None, size
        if size - pos < 9:
            reason = "a cut record header"
        else:
            opcode, length = _HEAD.unpack_from(mm, pos)
            end = pos + 9 + length
            if end > size:
                reason = "a record longer than the rest of the file"
            elif opcode not in _OPCODES or (opcode == Opcode.HEADER) != (pos == len(MCAP0_MAGIC)):
                reason = f"an unexpected opcode {opcode:#04x}"
            else:
                try:
                    records = _record(opcode, mm[pos + 9:end], scan)
                except _BadRecordError as bad:
                    if bad.framed:            # skip just this chunk, by its own length
                        yield _damage(scan, pos, end - pos, bad.reason)
                        pos = end
                        continue
                    reason = bad.reason
                if records is None:           # DataEnd or Footer: the data is over
                    scan.truncated = summary_start is None
                    scan.dropped = size - end if scan.truncated else 0
                    return
        if reason is not None:
            resume = _resync(mm, pos + 1, size, summary_start)
            if resume is None:                # nothing whole after it: the file was cut here
                scan.truncated, scan.dropped = True, size - pos
                return
            yield _damage(scan, pos, resume - pos, reason)
            pos = resume
            continue
        for r in records or ():
            if isinstance(r, Schema):
                scan.schemas[r.id] = r
            elif isinstance(r, Channel):
                scan.channels[r.id] = r
            elif isinstance(r, Message):
                yield r
        pos = end


def _damage(scan: Scan, offset: int, length: int, reason: str) -> Damage:
    damage = Damage(offset, length, reason)
    scan.damage.append(damage)
    return damage
