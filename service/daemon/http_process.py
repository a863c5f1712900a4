"""The daemon's side of its HTTP process: `HttpProcess` starts it, answers its calls, restarts it, ends it.

Start: a socket pair for the main channel and a SOCK_SEQPACKET one for state reads (`service.api.snapshots`,
served on the control core's loop), then ``python -m service.api.worker FD SNAPSHOT_FD``. On the main channel
the hellos come first (`service.api.wire`): a worker of another install is refused before anything of it is
unpickled. Then the `WorkerSetup` (the `WorkerConfig`, its geometry as plain data), the `HttpAccess` (tokens,
Host allow-list, CORS origins, body limit, warnings) as one JSON frame of its own (`send_access`), and the
worker's `Listening` (or `Failed`).
The snapshot channel carries each snapshot's state, plain data (`service.daemon.local.encode_state`).

Run: each `Call` is answered in a task of its own, from the table `service.daemon.local.answers` makes: a declared
command run on the controller, its request validated and its answer checked against its declaration, a query
(events, the kinematics solved on its geometry) or the metrics page; plain data in and out, refusals as
`Refusal`.
A `Ping` every `ping_interval`; a worker that dies, or answers no ping for `ping_timeout`, is killed and started
again on the same port, after a backoff.

Shutdown order: the daemon disables the drives first, then `close` ends the HTTP process by closing its socket
(it ignores SIGINT and SIGTERM, so that the daemon alone decides when), killing it if it is still there in 5 s.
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
import sys
from collections.abc import Iterable
from typing import Any, Protocol

from service import views
from service.access import ACCESS_FRAME, HttpAccess
from service.api.contract import MetricsRender, Refusal
from service.api.snapshots import SnapshotServer, SnapshotSource
from service.api.wire import (
    Call,
    CallError,
    CallResult,
    Failed,
    Listening,
    Message,
    Ping,
    Pong,
    SetLogging,
    WorkerConfig,
    WorkerSetup,
    check_hello,
    pack_exception,
    read_hello,
    read_message,
    send_hello,
    send_message,
)
from service.commands import COMMANDS, Command
from service.daemon.local import CoreAPI, answers, encode_state
from service.logs import LogFormat
from service.model import ControllerError, StateSnapshot
from service.reconnect import Backoff

__all__ = ["DaemonController", "HttpProcess", "send_access", "worker_setup"]

log = logging.getLogger(__name__)

# The HTTP process imports FastAPI and uvicorn: generous, on a loaded machine.
_START_TIMEOUT_S = 60.0
# Registering or removing the snapshot channel on the core's loop takes microseconds when the core runs.
_CORE_CALL_TIMEOUT_S = 2.0


class DaemonController(CoreAPI, SnapshotSource, Protocol):
    """What the HTTP process's calls and state reads run on (`service.controller.Controller`)."""


def send_access(writer: asyncio.StreamWriter, access: HttpAccess) -> None:
    """Write `access` to the HTTP process, after the `WorkerSetup`: its JSON after `ACCESS_FRAME`, its length.

    Not one of the channel's pickled messages (`service.api.wire`), whose fields the channel's fingerprint
    covers: `HttpAccess` is plain data already, and the HTTP process checks it as it parses it.
    """
    body = access.to_json()
    writer.write(ACCESS_FRAME.pack(len(body)) + body)


def worker_setup(config: WorkerConfig) -> WorkerSetup:
    """``config`` as the HTTP process gets it: the geometry as GET /v1/geometry's body, plain data."""
    return WorkerSetup(host=config.host, port=config.port, token=config.token, robot=config.robot,
                       geometry=views.geometry_dict(config.geometry), log_level=config.log_level,
                       log_format=config.log_format, cpus=config.cpus)


class HttpProcess:
    """The REST API's process, seen from the daemon: start, serve its calls, restart if it dies or hangs, close.

    Args:
        config: host, port, robot, geometry and logging for the HTTP process.
        controller: what the calls run on, and where the snapshot channel is served from (the daemon's
            `Controller`, on its core's loop).
        render_metrics: the Prometheus exposition, for GET /metrics.
        backoff: delays between restarts of an HTTP process that died.
        ping_interval: seconds between liveness pings; an HTTP process that answers none for `ping_timeout`
            seconds is hung (its event loop stuck) and is killed and restarted like one that died.
        access: who the API answers (`service.access.resolve_access`); default: the command token in
            ``config.token``, if any, and loopback names only.
        commands: the declared commands it answers (`service.commands.COMMANDS`; the HTTP process has those).
    """

    # How the HTTP process is started, after the interpreter (tests start other versions of it).
    worker_command: tuple[str, ...] = ("-m", "service.api.worker")

    def __init__(
        self,
        config: WorkerConfig,
        controller: DaemonController,
        render_metrics: MetricsRender,
        *,
        backoff: Backoff | None = None,
        ping_interval: float = 5.0,
        ping_timeout: float = 20.0,
        access: HttpAccess | None = None,
        commands: Iterable[Command] = COMMANDS,
    ) -> None:
        self.config = config
        self.access = access if access is not None else HttpAccess(command_token=config.token)
        self.ping_interval = ping_interval
        self.ping_timeout = ping_timeout
        self.controller = controller
        self._answers = answers(controller, render_metrics, commands)
        self._snapshot_server: SnapshotServer[StateSnapshot] | None = None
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
            OSError: it could not listen (the message says where), exited or hung during start-up, or runs
                another install (`VersionMismatch`, naming both versions).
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
            send_message(self._writer, SetLogging(level, fmt))

    async def _spawn(self) -> asyncio.StreamReader:
        ours, theirs = socket.socketpair()
        snapshot_ours, snapshot_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        fds = [theirs, snapshot_theirs]
        self._snapshot_server = SnapshotServer(snapshot_ours, self.controller.snapshot, encode_state)
        # Keep systemd's notify socket to the daemon: READY and WATCHDOG are its word alone.
        env = {k: v for k, v in os.environ.items() if k not in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")}
        try:
            await self.controller.run_on_core(self._snapshot_server.start)
            process = await asyncio.create_subprocess_exec(
                sys.executable, *self.worker_command, *(str(fd.fileno()) for fd in fds),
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
        where = f"{self.config.host}:{config.port}"
        try:
            async with asyncio.timeout(_START_TIMEOUT_S):
                first = await self._handshake(reader, writer, config)
        except TimeoutError:
            await self._end_process()
            raise OSError(f"HTTP process did not start listening on {where} in {_START_TIMEOUT_S:g} s") from None
        except BaseException:
            await self._end_process()
            raise
        if not isinstance(first, Listening):
            await self._end_process()
            if isinstance(first, Failed):
                raise OSError(first.reason)  # the worker's `start_serving` error, which names the address
            why = ("it exited during start-up" if first is None
                   else f"it sent {type(first).__name__} before saying it listens")
            raise OSError(f"HTTP server could not listen on {where}: {why}")
        self.port = first.port
        return reader

    async def _handshake(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, config: WorkerConfig
    ) -> Message | None:
        """Hellos, then the config; the worker's first message after them, or None if it exited.

        Raises:
            VersionMismatch: the worker runs another install (nothing of it is unpickled).
            ConnectionError: its first message is not a hello, or a later one is not a message.
        """
        send_hello(writer)
        peer = f"the HTTP process (pid {self.pid})"
        theirs = await read_hello(reader, peer)
        if theirs is None:
            return None
        check_hello(theirs, peer)
        send_message(writer, worker_setup(config))
        send_access(writer, self.access)
        try:
            return await read_message(reader)
        except (pickle.UnpicklingError, AttributeError, ImportError, TypeError, ValueError) as exc:
            raise ConnectionError(f"{peer} sent an unreadable first message: {type(exc).__name__}: {exc}") from None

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
                except OSError as exc:  # a version mismatch too: its message names both installs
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
                send_message(self._writer, Ping(n))

    async def _serve(self, reader: asyncio.StreamReader) -> None:
        """Answer calls until the HTTP process closes its end."""
        while True:
            try:
                message = await read_message(reader)
            except Exception as exc:  # a broken stream: end this process and start a new one, never stop serving
                log.error("dropping the HTTP process's connection: %s: %s", type(exc).__name__, exc)
                return
            match message:
                case None:
                    return
                case Pong():
                    self._last_pong = asyncio.get_running_loop().time()
                case Call(id=call_id, method=method, kwargs=kwargs):
                    task = asyncio.create_task(self._answer(call_id, method, kwargs))
                    self._calls.add(task)
                    task.add_done_callback(self._calls.discard)
                case _:
                    log.error("unexpected message from the HTTP process: %s", type(message).__name__)

    async def _answer(self, call_id: int, method: str, kwargs: dict[str, Any]) -> None:
        writer = self._writer
        reply: CallResult | CallError
        try:
            target = self._answers.get(method)
            if target is None:  # a bug, never a user's input: a 409 as any controller error
                raise Refusal(409, {"error": "controller_error",
                                    "message": f"unknown call {method!r} from the HTTP process"})
            reply = CallResult(call_id, await target(**kwargs))
        except Exception as exc:
            reply = CallError(call_id, pack_exception(exc))
        if writer is not None and writer is self._writer and not writer.is_closing():
            try:
                send_message(writer, reply)
            except (pickle.PicklingError, TypeError, AttributeError) as exc:
                why = RuntimeError(f"{method}: its result cannot be sent to the HTTP process: {exc}")
                send_message(writer, CallError(call_id, pack_exception(why)))

    async def _close_snapshot_server(self) -> None:
        server, self._snapshot_server = self._snapshot_server, None
        if server is None:
            return
        try:
            await asyncio.wait_for(self.controller.run_on_core(server.close), _CORE_CALL_TIMEOUT_S)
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
