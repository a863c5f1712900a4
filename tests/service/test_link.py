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


@pytest.mark.parametrize("url", ["socket://127.0.0.1", "socket://:7000", "socket://127.0.0.1:notaport"])
async def test_a_socket_url_without_host_and_port_is_refused_naming_it(url: str) -> None:
    link = Link(url, baud=0, on_data=lambda data, t: None, on_lost=lambda exc: None)
    with pytest.raises(LinkError, match=f"cannot open {url}"):
        await link.open()
    assert not link.is_open


async def test_a_refused_connection_names_the_url() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    listener.close()  # nothing listens there now
    link = Link(f"socket://127.0.0.1:{port}", baud=0, on_data=lambda data, t: None, on_lost=lambda exc: None)
    with pytest.raises(LinkError, match=f"socket://127.0.0.1:{port}"):
        await link.open()


def test_the_link_runs_on_uvloop_as_on_asyncio() -> None:
    """The core's thread runs uvloop (service.core.runner): the same bytes both ways on either loop."""
    from service.core.runner import new_event_loop

    async def echo_once() -> tuple[bytes, int]:
        listener = socket.create_server(("127.0.0.1", 0))
        listener.setblocking(False)
        port = listener.getsockname()[1]
        received: list[bytes] = []
        link = Link(f"socket://127.0.0.1:{port}", baud=0, on_data=lambda data, t: received.append(data),
                    on_lost=lambda exc: None)
        loop = asyncio.get_running_loop()
        try:
            await link.open()
            peer, _ = await loop.sock_accept(listener)
            with peer:
                link.write(b"ping")
                got = await loop.sock_recv(peer, 16)
                await loop.sock_sendall(peer, b"pong")
                for _ in range(200):
                    if received:
                        break
                    await asyncio.sleep(0.005)
                return got + b"".join(received), link.counters.writes
        finally:
            link.close()
            await link.wait_closed()
            listener.close()

    for kind in ("uvloop", "asyncio"):
        loop = new_event_loop(kind)
        try:
            assert type(loop).__module__.startswith(kind), type(loop)
            assert loop.run_until_complete(echo_once()) == (b"pingpong", 1), kind
        finally:
            loop.close()
    with pytest.raises(ValueError, match="uvloop, asyncio"):
        new_event_loop("trio")


async def _wait_for(received: list[bytes], size: int, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while sum(map(len, received)) < size and time.monotonic() < deadline:
        await asyncio.sleep(0.005)


async def test_paused_reading_holds_what_arrives_and_reads_it_at_once_when_due(
    wire: tuple[Link, socket.socket, list[bytes]],
) -> None:
    link, peer, received = wire
    loop = asyncio.get_running_loop()
    link.pause_until(loop.time() + 0.2)
    for _ in range(5):
        peer.sendall(b"s" * 27)  # five STATE-sized frames, 20 ms apart
        await asyncio.sleep(0.02)
    assert received == [] and link.unread() == 5 * 27, "paused: the bytes wait in the kernel"
    await _wait_for(received, 5 * 27)
    assert received == [b"s" * 27 * 5], "read in one chunk once the pause is over"
    peer.sendall(b"t")
    await _wait_for(received, 5 * 27 + 1)
    assert received[-1] == b"t", "reading goes on per chunk after the pause"


async def test_resume_reads_what_waits_without_waiting_for_the_pause_to_end(
    wire: tuple[Link, socket.socket, list[bytes]],
) -> None:
    link, peer, received = wire
    loop = asyncio.get_running_loop()
    link.pause_until(loop.time() + 60.0)
    peer.sendall(b"abc")
    await asyncio.sleep(0.05)
    assert received == []
    link.resume()
    await _wait_for(received, 3, timeout=1.0)
    assert b"".join(received) == b"abc"
    link.resume()  # not paused: nothing happens
    link.pause_until(loop.time() + 60.0)
    link.pause_until(loop.time() + 0.05)  # a newer pause replaces the older one's end
    peer.sendall(b"d")
    await _wait_for(received, 4, timeout=2.0)
    assert b"".join(received) == b"abcd"


async def test_closing_a_paused_link_leaves_no_timer(wire: tuple[Link, socket.socket, list[bytes]]) -> None:
    link, _, _ = wire
    loop = asyncio.get_running_loop()
    link.pause_until(loop.time() + 60.0)
    link.close()
    link.resume()  # after close: a no-op, not an error
    link.pause_until(loop.time() + 60.0)  # likewise
    assert link._resume is None
