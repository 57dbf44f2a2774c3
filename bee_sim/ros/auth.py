"""Who may speak in a run: its identity, its keys, and the MAC every message carries.

DDS-Security is not built into the PyPI Fast DDS wheels, so the service authenticates at the
application level (docs/ros.md, "Threat model"). The world draws, per run, a run id, a run key
(held by every process of the run: it signs what all of them read), a key per bee and a key for
the retask node, with `secrets`. It hands each process its credentials through a channel no
other user can read: an inherited pipe for the processes it spawns, a 0600 file for agents
started by hand (`--no-spawn`). Every message carries its run id and an HMAC-SHA256 over all its
other fields, so a message from outside the run, or changed on the way, is told apart and never
applied.
"""

from __future__ import annotations

import argparse
import array
import contextlib
import hmac
import json
import os
import secrets
import stat
import struct
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

KEY_BYTES = 32
MAC_BYTES = 32  # HMAC-SHA256
_DIGEST = "sha256"


class CredentialsError(Exception):
    """Credentials that cannot be used; the message is one line."""


# ---------------------------------------------------------------- the keys of a run

@dataclass(frozen=True)
class Credentials:
    """What one process of a run holds: the run id, the run key, its own key (a bee's, the
    retask node's or, for the world, none) and, for the world and the retask node, every bee's
    key (they check the bees' messages)."""
    run: str
    role: str                      # world | agent | retask
    run_key: bytes
    key: bytes = b""
    bee: int = -1
    bee_keys: tuple[bytes, ...] = ()
    retask_key: bytes = b""

    def to_json(self) -> str:
        return json.dumps({"run": self.run, "role": self.role, "bee": self.bee,
                           "run_key": self.run_key.hex(), "key": self.key.hex(),
                           "bee_keys": [k.hex() for k in self.bee_keys],
                           "retask_key": self.retask_key.hex()})

    @classmethod
    def from_json(cls, text: str, where: str) -> Credentials:
        try:
            d = json.loads(text)
            return cls(run=str(d["run"]), role=str(d["role"]), bee=int(d["bee"]),
                       run_key=bytes.fromhex(d["run_key"]), key=bytes.fromhex(d["key"]),
                       bee_keys=tuple(bytes.fromhex(k) for k in d["bee_keys"]),
                       retask_key=bytes.fromhex(d["retask_key"]))
        except (ValueError, KeyError, TypeError) as exc:
            raise CredentialsError(f"{where}: not bee_sim credentials ({exc})") from None


@dataclass(frozen=True)
class RunKeys:
    """Every key of one run, as the world draws them."""
    run: str
    run_key: bytes
    retask_key: bytes
    bee_keys: tuple[bytes, ...] = field(repr=False)

    @classmethod
    def draw(cls, n_bees: int, run: str | None = None) -> RunKeys:
        """Fresh keys; `run` defaults to a random id (two worlds never share one)."""
        return cls(run=run or secrets.token_hex(8), run_key=secrets.token_bytes(KEY_BYTES),
                   retask_key=secrets.token_bytes(KEY_BYTES),
                   bee_keys=tuple(secrets.token_bytes(KEY_BYTES) for _ in range(n_bees)))

    def for_world(self) -> Credentials:
        return Credentials(self.run, "world", self.run_key, bee_keys=self.bee_keys,
                           retask_key=self.retask_key)

    def for_bee(self, bee: int) -> Credentials:
        return Credentials(self.run, "agent", self.run_key, key=self.bee_keys[bee], bee=bee)

    def for_retask(self) -> Credentials:
        return Credentials(self.run, "retask", self.run_key, key=self.retask_key,
                           bee_keys=self.bee_keys)


# ---------------------------------------------------------------- handing them over

def pipe_with(credentials: Credentials | list[Credentials]) -> int:
    """A pipe holding the credentials (one process's, or a list for a process of several
    bees), written and closed; the read end, for a child to inherit
    (`subprocess.Popen(..., pass_fds=[fd])`). The parent closes it after the spawn."""
    if isinstance(credentials, Credentials):
        data = credentials.to_json().encode()
    else:
        data = ("[" + ",".join(c.to_json() for c in credentials) + "]").encode()
    read_fd, write_fd = os.pipe()
    try:
        if len(data) > 60_000:  # a pipe buffer holds 64 KiB: more would block before the spawn
            raise CredentialsError(f"credentials of {len(data)} bytes do not fit a pipe")
        os.write(write_fd, data)
    finally:
        os.close(write_fd)
    return read_fd


def read_fd_many(fd: int) -> list[Credentials]:
    """The credentials from an inherited pipe: one process's, or a list (several bees)."""
    chunks = []
    try:
        while chunk := os.read(fd, 65536):
            chunks.append(chunk)
        os.close(fd)
    except OSError as exc:
        raise CredentialsError(f"--key-fd {fd}: {exc.strerror or exc}") from None
    text, where = b"".join(chunks).decode(errors="replace"), f"--key-fd {fd}"
    try:
        items = json.loads(text)
    except ValueError:
        raise CredentialsError(f"{where}: not bee_sim credentials") from None
    items = items if isinstance(items, list) else [items]
    return [Credentials.from_json(json.dumps(item), where) for item in items]


def write_key_files(folder: Path, keys: RunKeys) -> Path:
    """One 0600 file per agent (`bee_<i>.key`) and one for the retask node (`retask.key`,
    written last), in a 0700 folder, for processes the world does not start itself. Each file
    appears whole (written aside, then renamed)."""
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(folder, 0o700)
    items = [(f"bee_{i}.key", keys.for_bee(i)) for i in range(len(keys.bee_keys))]
    for name, creds in [*items, ("retask.key", keys.for_retask())]:
        aside = folder / f".{name}.new"
        aside.unlink(missing_ok=True)
        fd = os.open(aside, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(creds.to_json())
        os.replace(aside, folder / name)
    return folder


def remove_key_files(folder: Path, keys: RunKeys) -> None:
    """The run's key files, once the run is over (its keys open nothing any more); the folder
    too when nothing else is left in it."""
    for i in range(len(keys.bee_keys)):
        (folder / f"bee_{i}.key").unlink(missing_ok=True)
    (folder / "retask.key").unlink(missing_ok=True)
    with contextlib.suppress(OSError):  # not empty: not only ours
        folder.rmdir()


def read_key_file(path: str | os.PathLike) -> Credentials:
    """Credentials from a key file; refused when other users could read it."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise CredentialsError(f"{p}: readable by other users (mode {stat.S_IMODE(mode):o}): "
                                   f"chmod 600 it")
        return Credentials.from_json(p.read_text(), str(p))
    except OSError as exc:
        raise CredentialsError(f"{p}: {exc.strerror or exc}") from None


def add_credential_arguments(parser: Any, key_file_help: str, many: bool = False) -> None:
    """--key-fd (the world's inherited pipe; not for users) and --key-file (once per bee for
    a process of several, `many`)."""
    parser.add_argument("--key-fd", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--key-file", default=[] if many else None, metavar="PATH",
                        action="append" if many else "store", help=key_file_help)


def _handed(args: Any, missing: str) -> list[Credentials]:
    """What `--key-fd` or `--key-file` (once, or once per bee) hands over; `missing` is the
    error when neither is given."""
    if args.key_fd is not None:
        return read_fd_many(args.key_fd)
    files = args.key_file if isinstance(args.key_file, list) else [args.key_file]
    if not any(files):
        raise CredentialsError(missing)
    return [read_key_file(p) for p in files]


def _of_role(many: list[Credentials], role: str) -> list[Credentials]:
    for c in many:
        if c.role != role:
            raise CredentialsError(f"the credentials are for {c.role}, not {role}")
    return many


def load_many(args: Any) -> list[Credentials]:
    """Agent credentials for a process of several bees: `--key-fd` (a list from the world) or
    one `--key-file` per bee."""
    return _of_role(_handed(args, "no credentials: the world hands them to the agent "
                                  "processes it starts; for one started by hand (world "
                                  "--no-spawn) pass --key-file <key-dir>/bee_<i>.key once per "
                                  "bee"), "agent")


def load_credentials(args: Any, role: str, started: tuple[str, str], key_file: str
                     ) -> Credentials:
    """The credentials `--key-fd` or `--key-file` hand a process of role `role`; refused when
    there are none, more than one process's, or another role's. `started` names the
    processes in the error (e.g. ("the agents", "an agent")), `key_file` the file to pass."""
    them, one = started
    many = _of_role(_handed(args, f"no credentials: the world hands them to {them} it starts; "
                                  f"for {one} started by hand (world --no-spawn) pass "
                                  f"--key-file <key-dir>/{key_file}"), role)
    if len(many) != 1:
        raise CredentialsError(f"--key-fd {args.key_fd}: the credentials of {len(many)} bees, "
                               f"for one process of one")
    return many[0]


# ---------------------------------------------------------------- the MAC of a message

_SCALAR = {"boolean": "?", "octet": "B", "uint8": "B", "int8": "b", "uint16": "H",
           "int16": "h", "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q",
           "float": "f", "double": "d"}


@dataclass(frozen=True)
class _Layout:
    """A message class's fields by how they are encoded (`mac` left out): the scalars packed
    at once, then each other field length-prefixed, so no two messages encode the same."""
    scalars: tuple[str, ...]
    packed: struct.Struct
    fields: tuple[tuple[str, str], ...]  # (slot, kind): array, string, nested, list


@cache
def _layout(cls: type) -> _Layout:
    scalars, fmt, fields = [], "<", []
    for name, typ in cls.get_fields_and_field_types().items():
        if name == "mac":
            continue
        slot = f"_{name}"
        if typ in _SCALAR:
            scalars.append(slot)
            fmt += _SCALAR[typ]
        elif typ == "string":
            fields.append((slot, "string"))
        elif typ.startswith("sequence<") and "/" in typ:
            fields.append((slot, "nested"))
        elif typ.startswith("sequence<") and typ[9:-1] in _SCALAR and typ[9:-1] != "boolean":
            fields.append((slot, "array"))
        else:
            fields.append((slot, "list"))
    return _Layout(tuple(scalars), struct.Struct(fmt), tuple(fields))


def _put(msg: Any, out: list[bytes]) -> None:
    lay = _layout(type(msg))
    out.append(lay.packed.pack(*[getattr(msg, s) for s in lay.scalars]))
    for slot, kind in lay.fields:
        v = getattr(msg, slot)
        if kind == "nested":
            out.append(struct.pack("<I", len(v)))
            for m in v:
                _put(m, out)
            continue
        if kind == "array":
            b = v.tobytes()
        elif kind == "string":
            b = v.encode()
        else:  # bool[] and other plain lists
            b = repr([int(x) if isinstance(x, bool) else x for x in v]).encode()
        out.append(struct.pack("<I", len(b)))
        out.append(b)


def mac_input(msg: Any) -> bytes:
    """What a message's MAC is over: its fields (all but `mac`), as _Layout encodes them."""
    parts: list[bytes] = []
    _put(msg, parts)
    return b"".join(parts)


def mac_of(msg: Any, key: bytes) -> bytes:
    return hmac.digest(key, mac_input(msg), _DIGEST)


def sign(msg: Any, run: str, key: bytes) -> Any:
    """Stamp the message with the run and its MAC; returns it."""
    msg.run = run
    msg.mac = array.array("B", mac_of(msg, key))  # an array: the setter checks no elements
    return msg


def verify(msg: Any, key: bytes) -> bool:
    """Whether the message's MAC is the key's over its content (constant time). A message read
    in place from its bytes (bee_sim.ros.wire.Wire) checks itself."""
    if hasattr(msg, "mac_ok"):
        return bool(msg.mac_ok(key))
    return len(key) > 0 and hmac.compare_digest(bytes(msg.mac), mac_of(msg, key))


class Signer:
    """Signs a process's outgoing messages with the right key of its credentials."""

    def __init__(self, credentials: Credentials):
        self.c = credentials

    def own(self, msg: Any) -> Any:
        """With this process's own key (an agent's bee key, the retask node's key)."""
        return sign(msg, self.c.run, self.c.key)

    def run(self, msg: Any) -> Any:
        """With the run key: for what every process of the run reads."""
        return sign(msg, self.c.run, self.c.run_key)

    def to_bee(self, msg: Any, bee: int) -> Any:
        """With bee `bee`'s key: for what only its agent reads (the world holds every key)."""
        return sign(msg, self.c.run, self.c.bee_keys[bee])

    def to_retask(self, msg: Any) -> Any:
        return sign(msg, self.c.run, self.c.retask_key)
