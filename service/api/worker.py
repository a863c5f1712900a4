"""The HTTP process: ``python -m service.api.worker FD [SNAPSHOT_FD]``, started by the daemon
(`service.api.remote.HttpProcess`).

FD is its end of a socket pair. The first message on it is a `WorkerConfig`; the process answers ("listening",
port) once uvicorn listens, or ("failed", why), and serves the REST API until the daemon closes the socket.
SNAPSHOT_FD, if given, is its end of the snapshot channel (`SnapshotReader`), which state reads take.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import socket
import sys
from typing import Any

from service.api.remote import (
    RemoteController,
    SnapshotReader,
    WorkerConfig,
    bound_port,
    build_server,
    read_message,
    send_message,
    start_serving,
)
from service.logs import setup_logging

__all__ = ["main"]

log = logging.getLogger("service.api.worker")


async def serve(fd: int, snapshot_fd: int | None = None) -> int:
    reader, writer = await asyncio.open_unix_connection(sock=socket.socket(fileno=fd))
    snapshots = None if snapshot_fd is None else SnapshotReader(socket.socket(fileno=snapshot_fd))
    first = await read_message(reader)
    if first is None:
        return 0  # the daemon went away before configuring us
    if first[0] != "config" or not isinstance(first[1], WorkerConfig):
        raise ConnectionError(f"expected a WorkerConfig first, got {first[0]!r}")
    config: WorkerConfig = first[1]
    setup_logging(config.log_level, config.log_format)
    if config.cpus and os.sched_getaffinity(0) != config.cpus:
        # A restart comes from the daemon's main thread, pinned to the control core's CPU by loop.core_cpu.
        try:
            os.sched_setaffinity(0, config.cpus)
        except OSError as exc:
            log.warning("REST API stays on CPUs %s, not %s: %s", sorted(os.sched_getaffinity(0)),
                        sorted(config.cpus), exc)
    if snapshots is not None:
        snapshots.start()
    controller = RemoteController(reader, writer, robot=config.robot, geometry=config.geometry, snapshots=snapshots)
    server = build_server(controller, controller.render_metrics, host=config.host, port=config.port,
                          token=config.token)

    def on_message(message: tuple[Any, ...]) -> None:
        if message[0] == "log":
            setup_logging(message[1], message[2])
        elif message[0] == "ping":
            send_message(writer, ("pong", message[1]))  # from this event loop: proof that it still runs

    try:
        serving = await start_serving(server)
    except OSError as exc:
        send_message(writer, ("failed", str(exc)))
        await writer.drain()
        return 1
    send_message(writer, ("listening", bound_port(server)))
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
    if len(argv) not in (1, 2) or not all(arg.isdigit() for arg in argv):
        print("usage: python -m service.api.worker FD [SNAPSHOT_FD]  (started by hexapod serve)", file=sys.stderr)
        return 2
    return asyncio.run(serve(*(int(arg) for arg in argv)))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
