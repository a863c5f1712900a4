"""The REST API in a process of its own, serving the daemon's controller over a socket pair.

Why a process: in one process every HTTP request's Python work (routing, pydantic, JSON) holds the GIL that the
control core needs to answer a STATE, and at 200 requests/s that is where the core's late SETPOINTs came from
(bench/loop.py, docs/performance.md "Control loop"). The HTTP process has a GIL of its own; for each request the
daemon only pickles a snapshot or runs a command, tens of microseconds.

Two ends, one module so they cannot drift apart:

- `HttpProcess`, in the daemon: starts ``python -m service.api.worker``, answers its calls with the real controller,
  restarts it (with backoff) if it dies or stops answering pings, and ends it after the drives are off.
- `RemoteController`, in the HTTP process: the `ControllerAPI` the routes use, each method a call to the daemon.

State reads go over a channel of their own, answered on the control core's thread rather than the daemon's main
one (`SnapshotServer`, `SnapshotReader`; why, at "the snapshot channel" below); commands go over the main one.

Wire: each message is a 4-byte big-endian length and a pickle. Both ends are this package, started together over
a socket pair no other process holds, so pickle is safe here; it keeps snapshots and poses as they are. Exceptions
cross as (class, message, attributes) rebuilt without calling ``__init__``: most of ours take named fields there
(`PathRefused(error, arms, reasons, at)`), which plain pickling of an exception cannot rebuild.

The HTTP process ignores SIGINT and SIGTERM: the daemon decides the order of shutdown (drives off first) and ends
it by closing the socket. If the daemon dies, the socket closes too and the HTTP process exits.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import logging
import os
import pickle
import socket
import struct
import sys
from collections.abc import Awaitable, Callable, Generator
from dataclasses import dataclass
from typing import Any, Protocol

import uvicorn

from kinematics import Geometry, Pose
from service.api.app import create_app
from service.api.deps import ControllerAPI
from service.logs import LogFormat
from service.metrics import add_metrics_route
from service.model import ControllerError, CoreUnavailable, GoalAccepted, StateSnapshot
from service.reconnect import Backoff

__all__ = [
    "HttpProcess",
    "QuietServer",
    "RemoteController",
    "SnapshotReader",
    "SnapshotServer",
    "SnapshotSource",
    "WorkerConfig",
    "bound_port",
    "build_server",
    "start_serving",
]

log = logging.getLogger(__name__)

_HEADER = struct.Struct("!I")
_MAX_MESSAGE = 16 * 1024 * 1024
# The daemon's calls the HTTP process may make; anything else is refused (a bug, never a user's input).
_CALLS = frozenset({"read_snapshot", "enable", "disable", "stop", "reset", "submit_goal", "render_metrics"})
# The HTTP process imports FastAPI, uvicorn and the kinematics (compiled on a first install): generous.
_START_TIMEOUT_S = 60.0
# A call that takes longer than this means the core is wedged; the request is answered 503, not left hanging.
_CALL_TIMEOUT_S = 30.0
# Registering or removing the snapshot channel on the core's loop takes microseconds when the core runs.
_CORE_CALL_TIMEOUT_S = 2.0

MetricsRender = Callable[[], Awaitable[tuple[bytes, str]]]


@dataclass(frozen=True)
class WorkerConfig:
    """What the HTTP process needs, sent as the first message (not on the command line: the token is secret)."""

    host: str
    port: int
    token: str | None
    robot: str
    geometry: Geometry
    log_level: str
    log_format: LogFormat
    cpus: frozenset[int] | None = None  # the CPUs to run on, whatever the starting thread was pinned to


class QuietServer(uvicorn.Server):
    """uvicorn without its signal handlers: the daemon owns signals and decides the shutdown order."""

    @contextlib.contextmanager
    def capture_signals(self) -> Generator[None, None, None]:
        yield


def build_server(
    controller: ControllerAPI, render_metrics: MetricsRender, *, host: str, port: int, token: str | None
) -> QuietServer:
    """The REST app around `controller`, with GET /metrics, in uvicorn as the daemon runs it (in the HTTP process,
    or inline on its own loop)."""
    app = create_app(controller, token=token)
    add_metrics_route(app, render_metrics)
    return QuietServer(uvicorn.Config(app, host=host, port=port, log_config=None, access_log=False, lifespan="off"))


async def start_serving(server: QuietServer) -> asyncio.Task[None]:
    """Run `server` in a task and return the task once the server listens.

    Raises:
        OSError: it could not listen, naming the address (uvicorn logs the cause, such as the address in use).
    """
    where = f"{server.config.host}:{server.config.port}"

    async def serve() -> None:
        try:
            await server.serve()
        except SystemExit:
            # uvicorn exits when it cannot bind; a SystemExit out of a task would end the event loop at once,
            # skipping the clean stop. Make it an ordinary start-up error.
            raise OSError(f"HTTP server could not listen on {where}") from None

    task = asyncio.create_task(serve(), name="http")
    while not server.started:
        if task.done():
            task.result()  # re-raises why uvicorn could not start
            raise OSError(f"HTTP server could not listen on {where}: uvicorn stopped during start-up")
        await asyncio.sleep(0.01)
    return task


def bound_port(server: uvicorn.Server) -> int | None:
    """The port `server` listens on (the OS's choice with port 0), or None before it listens."""
    if not server.started:
        return None
    for srv in server.servers:
        for sock in srv.sockets:
            return int(sock.getsockname()[1])
    return None


# ---------------------------------------------------------------------------------------------------- the wire


def send_message(writer: asyncio.StreamWriter, message: tuple[Any, ...]) -> None:
    body = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    writer.write(_HEADER.pack(len(body)) + body)  # one write: concurrent senders never interleave


async def read_message(reader: asyncio.StreamReader) -> tuple[Any, ...] | None:
    """The next message, or None at end of stream."""
    try:
        (size,) = _HEADER.unpack(await reader.readexactly(_HEADER.size))
        if size > _MAX_MESSAGE:
            raise ConnectionError(f"message of {size} bytes from the other process (limit {_MAX_MESSAGE})")
        message = pickle.loads(await reader.readexactly(size))
    except asyncio.IncompleteReadError:
        return None
    if not isinstance(message, tuple) or not message:
        raise ConnectionError(f"malformed message from the other process: {type(message).__name__}")
    return message


# Exceptions of these packages (and builtins) cross as they are; the HTTP process can import their classes.
_OUR_PACKAGES = ("builtins", "kinematics", "protocol", "service")


def pack_exception(exc: BaseException) -> tuple[type[BaseException], tuple[Any, ...], dict[str, Any]]:
    """(class, args, attributes) of ``exc``; an exception of another package becomes a RuntimeError naming it
    (the REST layer's 500), since its class may not unpickle on the other side."""
    cls = type(exc)
    if cls.__module__.split(".")[0] not in _OUR_PACKAGES or "<locals>" in cls.__qualname__:
        return RuntimeError, (f"{cls.__module__}.{cls.__qualname__}: {exc}",), {}
    return cls, exc.args, dict(vars(exc))


def unpack_exception(packed: tuple[type[BaseException], tuple[Any, ...], dict[str, Any]]) -> BaseException:
    cls, args, attrs = packed
    exc = cls.__new__(cls, *args)
    exc.args = args
    vars(exc).update(attrs)
    return exc


class _Waiting:
    """Requests awaiting their reply, by number: both ends of the HTTP process's side (calls, state reads)."""

    def __init__(self) -> None:
        self._ids = itertools.count()
        self._futures: dict[int, asyncio.Future[Any]] = {}

    def add(self) -> tuple[int, asyncio.Future[Any]]:
        request_id = next(self._ids)
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._futures[request_id] = future
        return request_id, future

    def take(self, request_id: int) -> asyncio.Future[Any] | None:
        """The future still waiting for reply ``request_id``, no longer kept; None if that request has ended."""
        future = self._futures.pop(request_id, None)
        return None if future is None or future.done() else future

    def discard(self, request_id: int) -> None:
        self._futures.pop(request_id, None)

    def fail_all(self, exc: BaseException) -> None:
        for future in self._futures.values():
            if not future.done():
                future.set_exception(exc)
        self._futures.clear()


# ------------------------------------------------------------------------------------------ the snapshot channel
#
# GET /v1/state, /v1/pose and /healthz read the latest snapshot, at up to hundreds of requests per second. On the
# main channel each one was work for the daemon's main thread (read, unpickle the call, a task, pickle, write),
# and that Python work held the GIL the control core needed to answer a STATE: under 200 GET/s the core's
# response p99 was about twice what the same load of requests the daemon never sees gave (docs/performance.md).
# So reads have a channel of their own, served on the control core's event loop, between its ticks, by the
# thread that builds the snapshots: one SOCK_SEQPACKET message per request (its number) and per reply (the
# number and the pickled snapshot). The core never waits on it: a reply that does not fit is dropped, and that
# request times out in the HTTP process.

_REQUEST = struct.Struct("!Q")
# Largest reply read; a snapshot pickles to about 1 kB. (A bigger buffer would be allocated on every read.)
_MAX_SNAPSHOT = 64 * 1024
# Requests handled per wake-up of the core's loop; the rest wait for the next, so a burst cannot hold a tick.
_REQUESTS_PER_WAKE = 16


class SnapshotSource(Protocol):
    """What serves snapshots from the control core's thread (`service.controller.Controller`)."""

    def snapshot(self) -> StateSnapshot: ...

    async def run_on_core(self, fn: Callable[[], None]) -> None: ...


class SnapshotServer:
    """The daemon's end of the snapshot channel; `start` and `close` run on the control core's event loop."""

    def __init__(self, sock: socket.socket, snapshot: Callable[[], StateSnapshot]) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._snapshot = snapshot
        self._loop: asyncio.AbstractEventLoop | None = None

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        if self._loop is not None and self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
        self._sock.close()

    def _on_readable(self) -> None:
        for _ in range(_REQUESTS_PER_WAKE):
            try:
                request = self._sock.recv(_REQUEST.size)
            except BlockingIOError:
                return
            except OSError:
                self.close()
                return
            if not request:  # the HTTP process has gone; a new one gets a new channel
                self.close()
                return
            if len(request) != _REQUEST.size:
                log.error("snapshot channel: a request of %d bytes, not %d; ignored", len(request), _REQUEST.size)
                continue
            try:
                reply = request + pickle.dumps(self._snapshot(), protocol=pickle.HIGHEST_PROTOCOL)
            except Exception:  # never out of the core's loop; that request times out (503)
                log.exception("snapshot channel: the snapshot could not be sent")
                continue
            try:
                self._sock.send(reply)
            except BlockingIOError:
                log.warning("snapshot channel full: a reply dropped (is the HTTP process stuck?)")
            except OSError:
                self.close()
                return


class SnapshotReader:
    """The HTTP process's end of the snapshot channel: `read` asks for the latest snapshot and waits for it."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self._sock = sock
        self._waiting = _Waiting()
        self._lost: CoreUnavailable | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._sock.fileno(), self._on_readable)

    def close(self) -> None:
        self._fail(CoreUnavailable("the daemon's control process is gone"))

    async def read(self, timeout: float = _CALL_TIMEOUT_S) -> StateSnapshot:
        if self._lost is not None:
            raise CoreUnavailable(str(self._lost))  # a new one: raising one instance again grows its traceback
        request_id, future = self._waiting.add()
        try:
            self._sock.send(_REQUEST.pack(request_id))
            async with asyncio.timeout(timeout):
                snapshot: StateSnapshot = await future
                return snapshot
        except TimeoutError:  # before OSError, of which it is a subclass
            raise CoreUnavailable(f"the control core did not answer read_snapshot in {timeout:g} s") from None
        except BlockingIOError:
            raise CoreUnavailable("the control core is not taking snapshot requests (channel full)") from None
        except OSError as exc:  # the send: the daemon's end is closed
            self._waiting.discard(request_id)  # first: `_fail` would fail this future, and nobody awaits it now
            self._fail(CoreUnavailable(f"the daemon's control process is gone: {exc}"))
            raise CoreUnavailable(str(self._lost)) from None
        finally:
            self._waiting.discard(request_id)

    def _on_readable(self) -> None:
        while True:
            try:
                reply = self._sock.recv(_MAX_SNAPSHOT)
            except BlockingIOError:
                return
            except OSError as exc:
                self._fail(CoreUnavailable(f"the daemon's control process is gone: {exc}"))
                return
            if not reply:
                self._fail(CoreUnavailable("the daemon's control process is gone"))
                return
            (request_id,) = _REQUEST.unpack_from(reply)
            future = self._waiting.take(request_id)
            if future is None:
                continue  # that request timed out already
            try:
                snapshot = pickle.loads(reply[_REQUEST.size:])
            except Exception as exc:  # one reply we cannot read: that request fails (503), the others go on
                future.set_exception(CoreUnavailable(f"unreadable snapshot from the daemon: {exc}"))
                continue
            future.set_result(snapshot)

    def _fail(self, why: CoreUnavailable) -> None:
        if self._lost is None:
            self._lost = why
            if self._loop is not None and self._sock.fileno() >= 0:
                self._loop.remove_reader(self._sock.fileno())
            self._sock.close()
        self._waiting.fail_all(self._lost)


# ---------------------------------------------------------------------------------------------------- daemon side


class HttpProcess:
    """The REST API's process, seen from the daemon: start, serve its calls, restart if it dies or hangs, close.

    Args:
        config: host, port, token, robot, geometry and logging for the HTTP process.
        controller: what the calls run on (the daemon's `Controller`).
        render_metrics: the Prometheus exposition, for GET /metrics.
        snapshots: where the snapshot channel is served from (the daemon's `Controller`, on its core's loop);
            without it, state reads are calls on the main channel like the rest.
        backoff: delays between restarts of an HTTP process that died.
        ping_interval: seconds between liveness pings; an HTTP process that answers none for `ping_timeout`
            seconds is hung (its event loop stuck) and is killed and restarted like one that died.
    """

    def __init__(
        self,
        config: WorkerConfig,
        controller: ControllerAPI,
        render_metrics: MetricsRender,
        *,
        snapshots: SnapshotSource | None = None,
        backoff: Backoff | None = None,
        ping_interval: float = 5.0,
        ping_timeout: float = 20.0,
    ) -> None:
        self.config = config
        self.ping_interval = ping_interval
        self.ping_timeout = ping_timeout
        self.controller = controller
        self.render_metrics = render_metrics
        self.snapshots = snapshots
        self._snapshot_server: SnapshotServer | None = None
        self.backoff = backoff or Backoff(minimum=0.5, maximum=10.0)
        self.port: int | None = None
        self.restarts = 0
        self._process: asyncio.subprocess.Process | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._supervisor: asyncio.Task[None] | None = None
        self._calls: set[asyncio.Task[None]] = set()
        self._closing = False
        self._last_pong = 0.0

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    async def start(self) -> None:
        """Start the HTTP process and return once it listens.

        Raises:
            OSError: it could not listen (the message says where), or exited or hung during start-up.
        """
        reader = await self._spawn()
        self._supervisor = asyncio.create_task(self._supervise(reader), name="http-process")

    async def close(self) -> None:
        """End the HTTP process (closing its socket is the signal), killing it if it does not go in 5 s."""
        self._closing = True
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
        await self._end_process()
        for task in list(self._calls):
            task.cancel()

    def set_logging(self, level: str, fmt: LogFormat) -> None:
        """Pass a reloaded log level and format on (SIGHUP reaches the daemon only)."""
        self.config = dataclasses.replace(self.config, log_level=level, log_format=fmt)
        if self._writer is not None:
            send_message(self._writer, ("log", level, fmt))

    async def _spawn(self) -> asyncio.StreamReader:
        ours, theirs = socket.socketpair()
        fds = [theirs]
        if self.snapshots is not None:
            snapshot_ours, snapshot_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            fds.append(snapshot_theirs)
            self._snapshot_server = SnapshotServer(snapshot_ours, self.snapshots.snapshot)
            await self.snapshots.run_on_core(self._snapshot_server.start)
        # Keep systemd's notify socket to the daemon: READY and WATCHDOG are its word alone.
        env = {k: v for k, v in os.environ.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
        try:
            process = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "service.api.worker", *(str(fd.fileno()) for fd in fds),
                pass_fds=[fd.fileno() for fd in fds], env=env,
            )
        except BaseException:
            ours.close()
            await self._close_snapshot_server()
            raise
        finally:
            for fd in fds:
                fd.close()
        self._process = process
        reader, writer = await asyncio.open_unix_connection(sock=ours)
        self._writer = writer
        # After a restart, the port the first process got (port 0 would otherwise move the API).
        config = self.config if self.port is None else dataclasses.replace(self.config, port=self.port)
        send_message(writer, ("config", config))
        where = f"{self.config.host}:{config.port}"
        try:
            first = await asyncio.wait_for(read_message(reader), _START_TIMEOUT_S)
        except TimeoutError:
            await self._end_process()
            raise OSError(f"HTTP process did not start listening on {where} in {_START_TIMEOUT_S:g} s") from None
        if first is None or first[0] != "listening":
            await self._end_process()
            if first is not None and first[0] == "failed":
                raise OSError(first[1])  # the worker's `start_serving` error, which names the address
            why = "it exited during start-up" if first is None else f"it sent {first[0]!r} before saying it listens"
            raise OSError(f"HTTP server could not listen on {where}: {why}")
        self.port = int(first[1])
        return reader

    async def _supervise(self, reader: asyncio.StreamReader) -> None:
        while True:
            serving = asyncio.create_task(self._serve(reader))
            watching = asyncio.create_task(self._watch())
            try:
                await asyncio.wait({serving, watching}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                serving.cancel()
                watching.cancel()
            if self._closing:
                return
            if watching.done() and not watching.cancelled():
                log.error("HTTP process %s answered no ping for %g s: killing it", self.pid, self.ping_timeout)
                with contextlib.suppress(ProcessLookupError):
                    if self._process is not None:
                        self._process.kill()
            code = await self._end_process()
            log.error("HTTP process exited unexpectedly (status %s); restarting it", code)
            while True:
                await asyncio.sleep(self.backoff.next_delay())
                try:
                    reader = await self._spawn()
                except OSError as exc:
                    log.error("HTTP process restart failed: %s", exc)
                    continue
                break
            self.restarts += 1
            self.backoff.reset()
            log.info("HTTP process restarted (pid %s) on port %s", self.pid, self.port)

    async def _watch(self) -> None:
        """Ping the HTTP process; return when it has answered none for `ping_timeout` seconds."""
        loop = asyncio.get_running_loop()
        self._last_pong = loop.time()
        for n in itertools.count():
            await asyncio.sleep(self.ping_interval)
            if loop.time() - self._last_pong > self.ping_timeout:
                return
            if self._writer is not None:
                send_message(self._writer, ("ping", n))

    async def _serve(self, reader: asyncio.StreamReader) -> None:
        """Answer calls until the HTTP process closes its end."""
        while True:
            try:
                message = await read_message(reader)
            except Exception as exc:  # a broken stream: end this process and start a new one, never stop serving
                log.error("dropping the HTTP process's connection: %s: %s", type(exc).__name__, exc)
                return
            if message is None:
                return
            if message[0] == "pong":
                self._last_pong = asyncio.get_running_loop().time()
                continue
            if message[0] != "call" or len(message) != 4:
                log.error("unexpected message from the HTTP process: %r", message[0])
                continue
            task = asyncio.create_task(self._answer(*message[1:]))
            self._calls.add(task)
            task.add_done_callback(self._calls.discard)

    async def _answer(self, call_id: int, method: str, kwargs: dict[str, Any]) -> None:
        writer = self._writer
        try:
            if method not in _CALLS:
                raise ControllerError(f"unknown call {method!r} from the HTTP process")
            target = self.render_metrics if method == "render_metrics" else getattr(self.controller, method)
            reply: tuple[Any, ...] = ("result", call_id, await target(**kwargs))
        except Exception as exc:
            reply = ("error", call_id, pack_exception(exc))
        if writer is not None and writer is self._writer and not writer.is_closing():
            try:
                send_message(writer, reply)
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                why = RuntimeError(f"{method}: its result cannot be sent to the HTTP process: {exc}")
                send_message(writer, ("error", call_id, pack_exception(why)))

    async def _close_snapshot_server(self) -> None:
        server, self._snapshot_server = self._snapshot_server, None
        if server is None or self.snapshots is None:
            return
        try:
            await asyncio.wait_for(self.snapshots.run_on_core(server.close), _CORE_CALL_TIMEOUT_S)
        except (ControllerError, TimeoutError):  # the core's thread has stopped (or is stuck): its loop is no more
            server.close()

    async def _end_process(self) -> int | None:
        await self._close_snapshot_server()
        writer, process = self._writer, self._process
        self._writer = None
        if writer is not None:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()
        if process is None:
            return None
        try:
            return await asyncio.wait_for(process.wait(), 5.0)
        except TimeoutError:
            log.warning("HTTP process %d did not exit in 5 s: killing it", process.pid)
            with contextlib.suppress(ProcessLookupError):
                process.kill()
            return await process.wait()


# ---------------------------------------------------------------------------------------------------- HTTP side


class RemoteController:
    """`ControllerAPI` in the HTTP process: each method is a call to the daemon, which runs it on its controller."""

    def __init__(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, *, robot: str, geometry: Geometry,
        snapshots: SnapshotReader | None = None,
    ) -> None:
        self.robot = robot
        self.geometry = geometry
        self._snapshots = snapshots
        self._reader = reader
        self._writer = writer
        self._waiting = _Waiting()
        self._lost: BaseException | None = None
        # Closed until the daemon has heard ("listening", port): uvicorn accepts requests a moment before the
        # worker sees that it started, and a call must not reach the daemon ahead of that first message.
        self._open = asyncio.Event()

    def open(self) -> None:
        """Let calls go to the daemon (after the first message has been sent)."""
        self._open.set()

    async def read_snapshot(self) -> StateSnapshot:
        if self._snapshots is not None:
            return await self._snapshots.read()
        snapshot: StateSnapshot = await self._call("read_snapshot")
        return snapshot

    async def enable(self) -> None:
        await self._call("enable")

    async def disable(self) -> None:
        await self._call("disable")

    async def stop(self) -> None:
        await self._call("stop")

    async def reset(self) -> None:
        await self._call("reset")

    async def submit_goal(
        self, pose: Pose, *, duration: float | None = None, relative: bool = False
    ) -> GoalAccepted:
        accepted: GoalAccepted = await self._call("submit_goal", pose=pose, duration=duration, relative=relative)
        return accepted

    async def render_metrics(self) -> tuple[bytes, str]:
        rendered: tuple[bytes, str] = await self._call("render_metrics")
        return rendered

    async def run(self, on_message: Callable[[tuple[Any, ...]], None]) -> None:
        """Read the daemon's replies (and pass anything else to `on_message`) until it closes the socket."""
        try:
            while True:
                try:
                    message = await read_message(self._reader)
                except (pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError) as exc:
                    # One reply we cannot read: its call times out (503); the others go on.
                    log.error("unreadable message from the daemon: %s: %s", type(exc).__name__, exc)
                    continue
                if message is None:
                    break
                kind = message[0]
                if kind in ("result", "error"):
                    future = self._waiting.take(message[1])
                    if future is None:
                        continue  # the call timed out already
                    if kind == "result":
                        future.set_result(message[2])
                    else:
                        future.set_exception(unpack_exception(message[2]))
                else:
                    on_message(message)
        finally:
            self._lost = CoreUnavailable("the daemon's control process is gone")
            if self._snapshots is not None:
                self._snapshots.close()
            self._open.set()  # calls waiting to be let through fail now, not at their timeout
            self._waiting.fail_all(self._lost)

    async def _call(self, method: str, **kwargs: Any) -> Any:
        if self._lost is not None:
            raise self._lost
        call_id, future = self._waiting.add()  # before sending: the answer may come back before we await it
        try:
            async with asyncio.timeout(_CALL_TIMEOUT_S):
                await self._open.wait()
                if self._lost is not None:
                    raise self._lost
                send_message(self._writer, ("call", call_id, method, kwargs))
                return await future
        except TimeoutError:
            raise CoreUnavailable(f"the control core did not answer {method} in {_CALL_TIMEOUT_S:g} s") from None
        finally:
            self._waiting.discard(call_id)
