"""`service.link.Link` over a real TCP connection on loopback: a byte pipe, and what it can tell of unread bytes.

The stale-MCU check asks `unread()` before it calls the MCU silent: after a host stall, the MCU's STATE frames
may be sitting in the kernel's buffer, not lost.
"""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import AsyncIterator

import pytest

from service.link import Link, LinkError


@pytest.fixture
async def wire() -> AsyncIterator[tuple[Link, socket.socket, list[bytes]]]:
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    received: list[bytes] = []
    lost: list[Exception | None] = []
    link = Link(f"socket://127.0.0.1:{port}", baud=0, on_data=lambda data, t: received.append(data),
                on_lost=lost.append)
    await link.open()
    peer, _ = listener.accept()  # blocking: the connection is already queued
    listener.close()
    try:
        yield link, peer, received
    finally:
        link.close()
        peer.close()
        await asyncio.sleep(0)


async def test_bytes_written_arrive_as_written(wire: tuple[Link, socket.socket, list[bytes]]) -> None:
    link, peer, _ = wire
    link.write(b"\x03\x14\x00\x00")
    link.write(b"abc")
    peer.settimeout(5.0)
    got = b""
    while len(got) < 7:
        got += peer.recv(64)
    assert got == b"\x03\x14\x00\x00abc"
    assert link.counters.bytes_tx == 7 and link.counters.writes == 2


async def test_unread_counts_what_the_loop_has_not_read_yet(wire: tuple[Link, socket.socket, list[bytes]]) -> None:
    link, peer, received = wire
    peer.sendall(b"x" * 100)
    time.sleep(0.05)  # this loop is not running meanwhile: the bytes wait in the kernel, as in a host stall
    assert link.unread() == 100 and received == []
    await asyncio.sleep(0.05)
    assert b"".join(received) == b"x" * 100
    assert link.unread() == 0


async def test_a_closed_link_refuses_to_write_and_reports_nothing_unread(
    wire: tuple[Link, socket.socket, list[bytes]],
) -> None:
    link, _, _ = wire
    link.close()
    assert not link.is_open and link.unread() == 0
    with pytest.raises(LinkError, match="not open"):
        link.write(b"x")
