"""Stand-ins for the tests of the REST API in its own process (test_remote*.py): a controller that refuses, and
the daemon's two channels as socket pairs with a `RemoteController` on one end and no worker process."""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import AsyncIterator
from typing import Any

from kinematics import Geometry
from service import views
from service.api.client import RemoteController
from service.api.snapshots import SnapshotReader
from service.model import FaultLatched

HOME = {"x": 0.0, "y": 0.0, "z": 153.0, "roll": 0.0, "pitch": 0.0, "yaw": 0.0}


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


class NoController:
    """Stands in where a test needs no controller call to succeed."""

    robot = "none"
    geometry = Geometry.default()

    def add_listener(self, **_: Any) -> Any:
        return lambda: None

    def snapshot(self) -> Any:
        raise FaultLatched("fault latched: mcu_watchdog: test")

    async def run_on_core(self, fn: Any) -> None:
        fn()

    async def read_snapshot(self) -> Any:
        return self.snapshot()

    async def enable(self) -> None:
        raise FaultLatched("fault latched: mcu_watchdog: test")

    async def disable(self) -> None: ...

    async def stop(self) -> None: ...

    async def reset(self) -> None: ...

    async def submit_goal(self, pose: Any, *, duration: float | None = None, relative: bool = False) -> Any: ...


@contextlib.asynccontextmanager
async def channel_pair(
    *, opened: bool = True
) -> AsyncIterator[tuple[RemoteController, asyncio.StreamReader, asyncio.StreamWriter]]:
    a, b = socket.socketpair()
    snapshots, snapshots_peer = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader, writer = await asyncio.open_unix_connection(sock=a)
    peer_reader, peer_writer = await asyncio.open_unix_connection(sock=b)
    remote = RemoteController(reader, writer, robot="r", geometry=views.geometry_dict(Geometry.default()),
                              snapshots=SnapshotReader(snapshots))
    if opened:
        remote.open()
    try:
        yield remote, peer_reader, peer_writer
    finally:
        writer.close()
        peer_writer.close()
        snapshots_peer.close()
