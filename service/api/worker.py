"""The HTTP process: ``python -m service.api.worker FD SNAPSHOT_FD``, started by the daemon
(`service.daemon.HttpProcess`).

FD is its end of the main channel (`service.api.wire`). The daemon's hello comes first: of another install, this
process answers with its own hello (so the daemon can say which) and exits with status 3, having unpickled
nothing. Otherwise it sends its hello, reads the `WorkerSetup` and the `HttpAccess` frame
(`service.daemon.http_process.send_access`), answers `Listening` once uvicorn listens (or `Failed`), and serves the
REST API until the daemon closes the socket. SNAPSHOT_FD is its end of the snapshot
channel (`service.api.snapshots.SnapshotReader`), which state reads take.

What this process imports matters: the kinematics endpoints are calls to the daemon, so nothing here loads the
compiled solvers (numba, llvmlite: ~150 MB), and everything from the daemon is plain data, so nothing loads
numpy, scipy or `kinematics` either; tests/api/test_remote.py checks its memory maps for them.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import sys

from pydantic import ValidationError

from service.access import ACCESS_FRAME, ACCESS_FRAME_LIMIT, HttpAccess
from service.api.client import RemoteController
from service.api.serving import bound_port, build_server, start_serving
from service.api.snapshots import SnapshotReader
from service.api.wire import (
    Failed,
    Listening,
    Message,
    Ping,
    Pong,
    SetLogging,
    VersionMismatch,
    WorkerSetup,
    check_hello,
    our_hello,
    read_hello,
    read_message,
    send_hello,
    send_message,
)
from service.logs import setup_logging

__all__ = ["VERSION_MISMATCH", "main"]

log = logging.getLogger("service.api.worker")

# Exit status when the daemon runs another install (the daemon logs both versions).
VERSION_MISMATCH = 3


async def read_access(reader: asyncio.StreamReader) -> HttpAccess | None:
    """The daemon's `HttpAccess` frame (`service.daemon.http_process.send_access`), or None if the daemon went away
    first.

    Args:
        reader: the main channel, right after the `WorkerSetup`.

    Raises:
        ValueError: the frame is too long or not an `HttpAccess`, naming why.
    """
    try:
        (size,) = ACCESS_FRAME.unpack(await reader.readexactly(ACCESS_FRAME.size))
        if size > ACCESS_FRAME_LIMIT:
            raise ValueError(f"the daemon's access settings are {size} bytes (limit {ACCESS_FRAME_LIMIT})")
        body = await reader.readexactly(size)
    except asyncio.IncompleteReadError:
        return None
    try:
        return HttpAccess.from_json(body)
    except ValidationError as exc:
        raise ValueError(f"the daemon's access settings do not parse: {exc}") from None


async def serve(fd: int, snapshot_fd: int) -> int:
    reader, writer = await asyncio.open_unix_connection(sock=socket.socket(fileno=fd))
    snapshots = SnapshotReader(socket.socket(fileno=snapshot_fd))
    try:
        theirs = await read_hello(reader, "the daemon")
        if theirs is None:
            return 0  # the daemon went away before saying hello
        check_hello(theirs, "the daemon")
    except VersionMismatch as exc:
        send_hello(writer)  # the daemon speaks hellos: let it log both versions too
        await writer.drain()
        log.error("not serving: %s", exc)
        return VERSION_MISMATCH
    except ConnectionError as exc:  # no hello: a daemon from before version checks, which would not read ours
        log.error("not serving: %s", exc)
        return VERSION_MISMATCH
    send_hello(writer)
    first = await read_message(reader)
    if first is None:
        return 0  # the daemon went away before configuring us
    if not isinstance(first, WorkerSetup):
        raise ConnectionError(f"expected a WorkerSetup first, got {type(first).__name__}")
    config = first
    setup_logging(config.log_level, config.log_format)
    try:
        access = await read_access(reader)
    except ValueError as exc:
        send_message(writer, Failed(f"HTTP process not started: {exc}"))
        await writer.drain()
        return 1
    if access is None:
        return 0  # the daemon went away before configuring us
    if config.cpus and os.sched_getaffinity(0) != config.cpus:
        # A restart comes from the daemon's main thread, pinned to the control core's CPU by loop.core_cpu.
        try:
            os.sched_setaffinity(0, config.cpus)
        except OSError as exc:
            log.warning("REST API stays on CPUs %s, not %s: %s", sorted(os.sched_getaffinity(0)),
                        sorted(config.cpus), exc)
    snapshots.start()
    controller = RemoteController(reader, writer, robot=config.robot, geometry=config.geometry, snapshots=snapshots)
    server = build_server(controller, controller.render_metrics, host=config.host, port=config.port,
                          access=access)

    def on_message(message: Message) -> None:
        match message:
            case SetLogging(level=level, format=fmt):
                setup_logging(level, fmt)
            case Ping(n=n):
                send_message(writer, Pong(n))  # from this event loop: proof that it still runs
            case _:
                log.error("unexpected message from the daemon: %s", type(message).__name__)

    try:
        serving = await start_serving(server)
    except OSError as exc:
        send_message(writer, Failed(str(exc)))
        await writer.drain()
        return 1
    port = bound_port(server)
    assert port is not None  # it listens
    send_message(writer, Listening(port))
    controller.open()
    reading = asyncio.create_task(controller.run(on_message), name="daemon-link")
    try:
        # Until the daemon closes the socket, or uvicorn stops by itself (then exit, and the daemon restarts us).
        done, _ = await asyncio.wait({reading, serving}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        reading.cancel()
        server.should_exit = True
        with contextlib.suppress(Exception):
            await asyncio.wait_for(serving, 5.0)
    return 0 if reading in done else 1


def main(argv: list[str]) -> int:
    # Only the daemon ends this process (by closing the socket), after the drives are off; a terminal's Ctrl-C
    # or a SIGTERM to every process of the unit (`systemctl kill`) must not take the API down first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if len(argv) != 2 or not all(arg.isdigit() for arg in argv):
        print(f"usage: python -m service.api.worker FD SNAPSHOT_FD  (started by hexapod serve; {our_hello()})",
              file=sys.stderr)
        return 2
    return asyncio.run(serve(int(argv[0]), int(argv[1])))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
