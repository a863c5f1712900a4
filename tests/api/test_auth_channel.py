"""How the HTTP process gets its access settings: one JSON frame after the `WorkerSetup`, checked as it is read.

The real daemon-to-worker path (a `hexapod serve` whose HTTP process enforces tokens from a file and a
credential) is tests/deploy/test_serve_auth.py; here the frame itself, on a real socket pair.
"""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import socket
from collections.abc import AsyncIterator

import pytest

from service.access import ACCESS_FRAME, ACCESS_FRAME_LIMIT, HttpAccess
from service.api.worker import read_access
from service.daemon.http_process import send_access


@contextlib.asynccontextmanager
async def pair() -> AsyncIterator[tuple[asyncio.StreamReader, asyncio.StreamWriter]]:
    """The worker's reader and the daemon's writer of one socket pair."""
    ours, theirs = socket.socketpair()
    reader, reader_side = await asyncio.open_unix_connection(sock=ours)
    _, writer = await asyncio.open_unix_connection(sock=theirs)
    try:
        yield reader, writer
    finally:
        for w in (writer, reader_side):
            w.close()
            with contextlib.suppress(OSError):
                await w.wait_closed()


async def test_the_access_settings_arrive_whole() -> None:
    access = HttpAccess(command_token=secrets.token_urlsafe(32), observe_token=secrets.token_urlsafe(32),
                        allowed_hosts=("localhost", "robot.lab"), cors_origins=("https://d.lab",),
                        max_body_bytes=4096, warnings=("exposed",))
    async with pair() as (reader, writer):
        send_access(writer, access)
        await writer.drain()
        assert await read_access(reader) == access


async def test_the_daemon_gone_first_is_none() -> None:
    async with pair() as (reader, writer):
        writer.write(ACCESS_FRAME.pack(100) + b"{")  # the daemon died mid-frame
        await writer.drain()
        writer.close()
        assert await read_access(reader) is None


@pytest.mark.parametrize(
    ("frame", "named"),
    [
        (ACCESS_FRAME.pack(ACCESS_FRAME_LIMIT + 1), "limit"),
        (ACCESS_FRAME.pack(9) + b"not json!", "do not parse"),
        (ACCESS_FRAME.pack(27) + b'{"max_body_bytes": "65536"}', "do not parse"),
    ],
)
async def test_a_broken_frame_is_refused_by_name(frame: bytes, named: str) -> None:
    async with pair() as (reader, writer):
        writer.write(frame)
        await writer.drain()
        with pytest.raises(ValueError, match=named):
            await read_access(reader)
