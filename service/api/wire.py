"""The channel between the daemon and its HTTP process: framing, the messages, and the version hello.

Framing: each message is a 4-byte big-endian length and a body. The first body each way is a `Hello` in JSON;
every later one is a pickled message dataclass. Both ends are this package, started together over a socket pair
no other process holds, so pickle is safe here — as long as both ends are the same install. An upgrade replaces
the files under a running daemon; an HTTP process (re)started then runs the new code, whose classes may not be
the ones the daemon pickles. So before any pickle crosses, each end sends its package version and `CHANNEL` and
checks the other's (`check_hello`): a mismatch is refused, and nothing of that process is unpickled.

What crosses is plain data (`service.api.contract`): the calls' arguments and results, the state, the geometry
are dicts, lists, strings and numbers in mm/deg, never a `kinematics` object, so the HTTP process never imports
numpy to unpickle one. Messages are frozen dataclasses, one per kind, dispatched on their type. The calls the
HTTP process may make (`calls`) are the declared commands (`service.commands`), each a `Call` of its name with
its validated request's fields, and the `QUERIES`: the async methods of `DaemonAPI` (the routes' `RestAPI`, and
the metrics page) less `read_state`, which takes the snapshot channel (`service.api.snapshots`), and less
`command`, the commands' envelope. `CHANNEL` covers the commands' request and result types, by their JSON
schemas: both ends validate against them, so a change to one is a change of the channel.

A call's failure crosses as a packed exception, and a request waits for its reply in `Pending`: both in
`service.api.replies`, named here too for the ends of this channel.
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
import inspect
import json
import pickle
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any, Protocol

from service.api.contract import RestAPI
from service.api.replies import PackedException, Pending, pack_exception, unpack_exception
from service.commands import COMMANDS, Command, by_name
from service.logs import LogFormat

if TYPE_CHECKING:
    from pydantic import BaseModel

    from kinematics import Geometry

__all__ = [
    "CALLS",
    "CHANNEL",
    "MESSAGES",
    "PACKAGE_VERSION",
    "QUERIES",
    "Call",
    "CallError",
    "CallResult",
    "DaemonAPI",
    "Failed",
    "Hello",
    "Listening",
    "Message",
    "PackedException",
    "Pending",
    "Ping",
    "Pong",
    "SetLogging",
    "VersionMismatch",
    "WorkerConfig",
    "WorkerSetup",
    "async_methods",
    "calls",
    "check_hello",
    "encode_hello",
    "our_hello",
    "pack_exception",
    "read_hello",
    "read_message",
    "send_hello",
    "send_message",
    "unpack_exception",
]

_HEADER = struct.Struct("!I")
_MAX_MESSAGE = 16 * 1024 * 1024
# A hello is a few dozen bytes; anything longer is not one (a pickle from an install without hellos).
_MAX_HELLO = 4096
_HELLO_TAG = "hexapod-http-channel"
# Bump on a change of meaning the fingerprint in CHANNEL cannot see (it sees the messages' fields, the queries'
# signatures and the commands' types). Revision 1 was the tuples without a hello; 2 pickled snapshots and
# `kinematics` objects; 3 carries plain data only, the snapshot channel the state dict rather than the snapshot;
# 4 carries the declared commands, a command's answer checked against its result type (enable's is None).
_CHANNEL_REVISION = 4

class DaemonAPI(RestAPI, Protocol):
    """Everything the HTTP process asks of the daemon: what the routes need, and the Prometheus page."""

    async def render_metrics(self) -> tuple[bytes, str]: ...


def async_methods(protocol: type) -> frozenset[str]:
    """The public async methods of ``protocol``, its bases' included."""
    return frozenset(name for name, member in inspect.getmembers(protocol, inspect.iscoroutinefunction)
                     if not name.startswith("_"))


# The daemon's calls besides the commands: what the routes read (the state aside) and the metrics page.
QUERIES = async_methods(DaemonAPI) - {"read_state", "command"}


def calls(commands: Iterable[Command] = COMMANDS) -> frozenset[str]:
    """The calls the HTTP process may make with ``commands`` declared: their names, and the `QUERIES`."""
    names = frozenset(by_name(commands))
    if names & QUERIES:
        raise ValueError(f"commands named as the daemon's queries: {sorted(names & QUERIES)}")
    return QUERIES | names


# The daemon's calls the HTTP process may make; anything else is refused (a bug, never a user's input).
CALLS = calls()


# ------------------------------------------------------------------------------------------------ the messages


@dataclass(frozen=True, slots=True)
class WorkerConfig:
    """How the daemon configures its HTTP process (`service.daemon.HttpProcess`); not itself a message:
    it goes as a `WorkerSetup`, the geometry in plain data."""

    host: str
    port: int
    token: str | None
    robot: str
    geometry: Geometry
    log_level: str
    log_format: LogFormat
    cpus: frozenset[int] | None = None  # the CPUs to run on, whatever the starting thread was pinned to


@dataclass(frozen=True, slots=True)
class WorkerSetup:
    """What the HTTP process needs, the daemon's first message (not on the command line: the token is secret)."""

    host: str
    port: int
    token: str | None
    robot: str
    geometry: dict[str, Any]  # GET /v1/geometry's body: `Geometry.to_mapping()` and the home pose
    log_level: str
    log_format: LogFormat
    cpus: frozenset[int] | None = None


@dataclass(frozen=True, slots=True)
class Listening:
    """The HTTP process's answer to its config: uvicorn listens, on `port` (the OS's choice for port 0)."""

    port: int


@dataclass(frozen=True, slots=True)
class Failed:
    """The HTTP process's answer to its config: it could not listen; `reason` names the address."""

    reason: str


@dataclass(frozen=True, slots=True)
class Call:
    """From the HTTP process: run ``method(**kwargs)`` and answer with the same `id`.

    ``method`` is one of `QUERIES` with its arguments, or a declared command's name with its request's fields,
    validated against `Command.request` here and again in the daemon (plain data: JSON-ready).
    """

    id: int
    method: str
    kwargs: dict[str, Any]


@dataclass(frozen=True, slots=True)
class CallResult:
    id: int
    value: Any


@dataclass(frozen=True, slots=True)
class CallError:
    id: int
    exception: PackedException


@dataclass(frozen=True, slots=True)
class Ping:
    """From the daemon; answered with `Pong` from the HTTP process's event loop, proof that it still runs."""

    n: int


@dataclass(frozen=True, slots=True)
class Pong:
    n: int


@dataclass(frozen=True, slots=True)
class SetLogging:
    """From the daemon: a reloaded log level and format (SIGHUP reaches the daemon only)."""

    level: str
    format: LogFormat


Message = WorkerSetup | Listening | Failed | Call | CallResult | CallError | Ping | Pong | SetLogging
MESSAGES: tuple[type[Message], ...] = (WorkerSetup, Listening, Failed, Call, CallResult, CallError, Ping, Pong,
                                       SetLogging)


def send_message(writer: asyncio.StreamWriter, message: Message) -> None:
    body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    writer.write(_HEADER.pack(len(body)) + body)  # one write: concurrent senders never interleave


async def _read_frame(reader: asyncio.StreamReader, limit: int) -> bytes | None:
    try:
        (size,) = _HEADER.unpack(await reader.readexactly(_HEADER.size))
        if size > limit:
            raise ConnectionError(f"message of {size} bytes from the other process (limit {limit})")
        return await reader.readexactly(size)
    except asyncio.IncompleteReadError:
        return None


async def read_message(reader: asyncio.StreamReader) -> Message | None:
    """The next message, or None at end of stream. Only after the hellos (`read_hello`) agreed.

    Raises:
        ConnectionError: a body that is not one of `MESSAGES` (or is too long).
        pickle.UnpicklingError, AttributeError, ImportError, ...: a body that does not unpickle.
    """
    body = await _read_frame(reader, _MAX_MESSAGE)
    if body is None:
        return None
    message = pickle.loads(body)
    if not isinstance(message, MESSAGES):
        raise ConnectionError(f"malformed message from the other process: {type(message).__name__}")
    return message


# --------------------------------------------------------------------------------------------------- the hello


def _package_version() -> str:
    try:
        return version("hexapod")
    except PackageNotFoundError:
        return "0+unknown"


def _schema(model: type[BaseModel] | None) -> str:
    return "null" if model is None else json.dumps(model.model_json_schema(), sort_keys=True)


def _fingerprint(commands: Iterable[Command] = COMMANDS) -> str:
    """A digest of every message's fields, every query's signature and every command's request and result
    schemas: a change to any of them changes CHANNEL."""
    parts = [f"{cls.__qualname__}({', '.join(f'{f.name}: {f.type}' for f in dataclasses.fields(cls))})"
             for cls in MESSAGES]
    parts += [f"{name}{inspect.signature(getattr(DaemonAPI, name))}" for name in sorted(QUERIES)]
    parts += [f"{c.name}: {_schema(c.request)} -> {_schema(c.result)}"
              for c in sorted(commands, key=lambda c: c.name)]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:12]


# Read once, at import: during an upgrade the installed metadata changes under a running daemon, which must go
# on naming the version it runs, not the one on disk.
PACKAGE_VERSION = _package_version()
CHANNEL = f"{_CHANNEL_REVISION}.{_fingerprint()}"


@dataclass(frozen=True, slots=True)
class Hello:
    """The first message each way, in JSON: which install an end runs."""

    version: str
    channel: str

    def __str__(self) -> str:
        return f"hexapod {self.version} (channel {self.channel})"


def our_hello() -> Hello:
    return Hello(PACKAGE_VERSION, CHANNEL)


class VersionMismatch(ConnectionError):
    """The other end runs another install: refused before anything of it is unpickled."""

    def __init__(self, peer: str, theirs: Hello, ours: Hello) -> None:
        super().__init__(
            f"{peer} runs {theirs}, this process {ours}: a new install replaced the files under a running daemon; "
            "restart the daemon (systemctl restart hexapod) to finish the upgrade"
        )
        self.theirs = theirs
        self.ours = ours


def encode_hello(hello: Hello) -> bytes:
    """``hello`` as it goes on the wire, framed."""
    body = json.dumps({"hello": _HELLO_TAG, "version": hello.version, "channel": hello.channel}).encode()
    return _HEADER.pack(len(body)) + body


def send_hello(writer: asyncio.StreamWriter) -> None:
    writer.write(encode_hello(our_hello()))


async def read_hello(reader: asyncio.StreamReader, peer: str) -> Hello | None:
    """The other end's hello, or None at end of stream. Never unpickles.

    Raises:
        ConnectionError: the first message is not a hello (an install from before hellos sends a pickle first).
    """
    no_hello = ConnectionError(f"{peer} sent no hello first (an install from before version checks?); "
                               f"this process runs {our_hello()}")
    try:
        body = await _read_frame(reader, _MAX_HELLO)
    except ConnectionError:  # too long for a hello: not read, let alone unpickled
        raise no_hello from None
    if body is None:
        return None
    try:
        fields = json.loads(body.decode())
        if fields.pop("hello") != _HELLO_TAG:
            raise ValueError(fields)
        return Hello(version=str(fields["version"]), channel=str(fields["channel"]))
    except (UnicodeDecodeError, ValueError, TypeError, KeyError, AttributeError):
        raise no_hello from None


def check_hello(theirs: Hello, peer: str) -> None:
    """Raise `VersionMismatch` unless the other end runs this package version and channel."""
    ours = our_hello()
    if theirs != ours:
        raise VersionMismatch(peer, theirs, ours)
