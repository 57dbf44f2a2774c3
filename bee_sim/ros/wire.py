"""The lockstep's two hot messages as bytes: an observation out and an action back, every bee,
every step, without building a Python message on either side (issue 12).

A run's observations always have the same shape: the same run id, the config's array sizes,
an empty `ended` and a 32-byte MAC. So their CDR serialization (what DDS carries) has a fixed
layout, and a numpy structured dtype can describe it: `Layout(BeeObservation, template)`.
Then

* encoding is filling fields of a zeroed record (all bees at once for the world) and taking its
  bytes, published with `Publisher.publish(bytes)`;
* decoding is `Layout.decode(buffer)` on what a `raw=True` subscription hands over: a `Wire`
  whose attributes are the message's fields, read from the buffer in place;
* the MAC is the one bee_sim.ros.auth defines over the fields (not over the CDR, whose padding
  bytes are whatever the serializer's buffer held): `Layout.mac_input` gathers the same bytes
  from the buffer.

A buffer of any other shape (another run's, a bee's last observation with `ended` set, a
forged size) does not fit the layout; `decode` returns None and the caller deserializes it
with rclpy, the slow path every message took before. Each layout checks itself when it is
made: the bytes rclpy serializes for its template decode to the template's values, and the
MAC input is auth's, or it raises LayoutError.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from .auth import MAC_BYTES, mac_input

_HEADER = b"\x00\x01\x00\x00"  # CDR little endian; alignment counts from the end of it
_PRIMITIVE = {"boolean": "?", "octet": "u1", "uint8": "u1", "int8": "i1", "uint16": "<u2",
              "int16": "<i2", "uint32": "<u4", "int32": "<i4", "float": "<f4"}


class LayoutError(ValueError):
    """A message that has no fixed layout here (nested or 8-byte fields, a check that failed)."""


class Layout:
    """The CDR bytes of `msg_class` messages shaped like `template`: its sequence lengths and
    its strings, fixed. Its `mac` must be the last field and MAC_BYTES long."""

    def __init__(self, msg_class: type, template: Any):
        fields = msg_class.get_fields_and_field_types()
        if list(fields)[-1:] != ["mac"]:
            raise LayoutError(f"{msg_class.__name__}: mac is not its last field")
        names, formats, offsets = [], [], []
        fixed: list[tuple[int, bytes]] = [(0, _HEADER)]  # bytes every fitting buffer has
        self.strings: dict[str, str] = {}
        scalars: list[Any] = []  # the MAC input: the scalars packed, in field order,
        others: list[Any] = []   # then each other field, length-prefixed
        off = len(_HEADER)

        def align(n: int) -> None:
            nonlocal off
            off += -(off - len(_HEADER)) % n

        for name, typ in fields.items():
            value = getattr(template, name)
            if typ in _PRIMITIVE:
                dt = np.dtype(_PRIMITIVE[typ])
                align(dt.itemsize)
                names.append(name)
                formats.append(dt)
                offsets.append(off)
                scalars.append((off, off + dt.itemsize))
                off += dt.itemsize
            elif typ == "string":
                data = value.encode()
                align(4)
                fixed.append((off, struct.pack("<I", len(data) + 1) + data + b"\0"))
                others += [struct.pack("<I", len(data)), (off + 4, off + 4 + len(data))]
                self.strings[name] = value
                off += 4 + len(data) + 1
            elif typ.startswith("sequence<") and typ[9:-1] in _PRIMITIVE and typ[9:-1] != "boolean":
                dt = np.dtype(_PRIMITIVE[typ[9:-1]])
                n = len(value)
                align(4)
                fixed.append((off, struct.pack("<I", n)))
                off += 4
                align(dt.itemsize)
                names.append(name)
                formats.append((dt, (n,)))
                offsets.append(off)
                if name != "mac":
                    others += [struct.pack("<I", n * dt.itemsize), (off, off + n * dt.itemsize)]
                off += n * dt.itemsize
            else:
                raise LayoutError(f"{msg_class.__name__}.{name}: {typ} has no fixed layout here")
        if len(template.mac) != MAC_BYTES:
            raise LayoutError(f"{msg_class.__name__}: the template's mac is not {MAC_BYTES} "
                              f"bytes")
        self.msg_class, self.size = msg_class, off
        self.dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets,
                               "itemsize": off})
        self._fixed = tuple(fixed)
        self._pieces = self._merge([*scalars, *others])
        self._zero = np.zeros(off, np.uint8)
        for o, b in fixed:
            self._zero[o:o + len(b)] = np.frombuffer(b, np.uint8)
        self._hmacs: dict[bytes, Any] = {}  # per key, keyed once (copied per message)
        self._check(template)

    @staticmethod
    def _merge(pieces: list[Any]) -> list[Any]:
        """Adjacent byte ranges and adjacent constants joined, so `mac_input` joins few."""
        out: list[Any] = []
        for p in pieces:
            if out and isinstance(p, tuple) and isinstance(out[-1], tuple) and out[-1][1] == p[0]:
                out[-1] = (out[-1][0], p[1])
            elif out and isinstance(p, bytes) and isinstance(out[-1], bytes):
                out[-1] += p
            else:
                out.append(p)
        return out

    def _check(self, template: Any) -> None:
        """rclpy's bytes of the template fit and decode to its values; its MAC input is auth's."""
        wire = self.decode(serialize_message(template))
        if wire is None:
            raise LayoutError(f"{self.msg_class.__name__}: rclpy's serialization does not fit "
                              f"the layout")
        for name in self.msg_class.get_fields_and_field_types():
            got, want = getattr(wire, name), getattr(template, name)
            if not np.array_equal(np.asarray(got), np.asarray(want)):
                raise LayoutError(f"{self.msg_class.__name__}.{name} decodes to {got!r}, "
                                  f"not {want!r}")
        if self.mac_input(wire.buf) != mac_input(template):
            raise LayoutError(f"{self.msg_class.__name__}: the MAC input differs from auth's")

    # ------------------------------------------------------------------ bytes

    def records(self, n: int = 1) -> np.ndarray:
        """n zeroed records with the fixed bytes (lengths, strings) in place, to fill."""
        return np.tile(self._zero, n).view(self.dtype)

    def decode(self, buf: bytes) -> Wire | None:
        """The buffer as a Wire if it has this layout, else None (deserialize it instead)."""
        if len(buf) != self.size:
            return None
        for at, fixed in self._fixed:
            if not buf.startswith(fixed, at):
                return None
        return Wire(self, buf, np.frombuffer(buf, self.dtype)[0])

    def mac_input(self, buf: bytes) -> bytes:
        """What auth.mac_of hashes for the message in `buf` (a buffer of this layout)."""
        mv = memoryview(buf)
        return b"".join([p if isinstance(p, bytes) else mv[p[0]:p[1]] for p in self._pieces])

    def mac(self, buf: bytes, key: bytes) -> bytes:
        """auth.mac_of of the message in `buf`."""
        h = self._hmacs.get(key)
        if h is None:
            h = self._hmacs[key] = hmac.new(key, digestmod=hashlib.sha256)
        h = h.copy()
        h.update(self.mac_input(buf))
        return h.digest()

    def signed(self, record: np.ndarray, key: bytes) -> bytes:
        """The record's bytes with its MAC under `key` in the last MAC_BYTES."""
        buf = record.tobytes()
        return buf[:-MAC_BYTES] + self.mac(buf, key)


class Wire:
    """A message read from its buffer: `wire.step` (a Python number), `wire.tasks` (a numpy
    array), ... as a deserialized message has them. Strings are the layout's; `buf` is what
    came (and what a recording keeps)."""

    def __init__(self, layout: Layout, buf: bytes, rec: Any):
        self.layout, self.buf = layout, buf
        self.__dict__.update(zip(layout.dtype.names, rec.item(), strict=True))
        self.__dict__.update(layout.strings)

    def mac_ok(self, key: bytes) -> bool:
        """Whether its MAC is the key's (constant time)."""
        return len(key) > 0 and hmac.compare_digest(self.buf[-MAC_BYTES:],
                                                     self.layout.mac(self.buf, key))


class Reader:
    """What a `raw=True` subscription hands over, read: a Wire when the bytes fit `layout`,
    else the message rclpy deserializes from them, else None (bytes that are no message of
    the type: the caller rejects them)."""

    def __init__(self, msg_class: type, layout: Layout | None = None):
        self.msg_class, self.layout = msg_class, layout

    def __call__(self, buf: bytes) -> Any | None:
        if self.layout is not None:
            wire = self.layout.decode(buf)
            if wire is not None:
                return wire
        try:
            return deserialize_message(buf, self.msg_class)
        except Exception:  # noqa: BLE001 - rclpy raises several kinds on bad CDR
            return None


def recorded(msg: Any) -> Any:
    """What a recording keeps of a message heard: a Wire's own bytes, else the message."""
    return msg.buf if isinstance(msg, Wire) else msg
