"""The snapshot channel (`service.api.snapshots`) on a real SOCK_SEQPACKET socket pair: replies find their
requests, failures stay with their read, and a snapshot is pickled once however many reads it answers."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import pickle
import socket
from collections.abc import AsyncIterator
from typing import Any

import pytest

from service.api.snapshots import SnapshotReader, SnapshotServer
from service.model import CoreUnavailable


@contextlib.asynccontextmanager
async def _channel(snapshot: Any) -> AsyncIterator[tuple[SnapshotReader, SnapshotServer]]:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    server, reader = SnapshotServer(ours, snapshot), SnapshotReader(theirs)
    server.start()
    reader.start()
    try:
        yield reader, server
    finally:
        server.close()
        reader.close()


async def test_snapshot_replies_find_their_requests() -> None:
    count = itertools.count()
    async with _channel(lambda: {"n": next(count)}) as (reader, _server):
        replies = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(40)))
    assert sorted(r["n"] for r in replies) == list(range(40))  # type: ignore[index]


async def test_a_snapshot_that_fails_is_a_503_for_that_read_only() -> None:
    fail = [True]

    def snapshot() -> Any:
        if fail[0]:
            fail[0] = False
            raise RuntimeError("no snapshot")
        return "fine"

    async with _channel(snapshot) as (reader, _server):
        with pytest.raises(CoreUnavailable, match="did not answer"):
            await reader.read(timeout=0.2)
        assert await reader.read(timeout=5.0) == "fine"


async def test_a_late_reply_is_dropped_and_the_next_read_gets_its_own() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    try:
        with pytest.raises(CoreUnavailable):
            await reader.read(timeout=0.05)  # nobody answers request 0
        late = ours.recv(64)
        ours.send(late + pickle.dumps("stale"))
        pending = asyncio.create_task(reader.read(timeout=5.0))
        await asyncio.sleep(0.05)
        request = ours.recv(64)
        assert request != late
        ours.send(request + pickle.dumps("fresh"))
        assert await pending == "fresh"
    finally:
        reader.close()
        ours.close()


async def test_a_closed_channel_fails_reads_at_once() -> None:
    async with _channel(lambda: "x") as (reader, server):
        pending = asyncio.create_task(reader.read(timeout=30.0))
        await asyncio.sleep(0)
        server.close()  # the daemon's end goes: the pending read and later ones fail now, not in 30 s
        async with asyncio.timeout(5.0):
            with pytest.raises(CoreUnavailable, match="gone"):
                await pending
            with pytest.raises(CoreUnavailable, match="gone"):
                await reader.read()


async def test_a_read_on_a_channel_whose_daemon_end_closed_fails_at_once() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    ours.close()  # before the loop has seen the end of the stream: the request's own send fails
    async with asyncio.timeout(5.0):
        with pytest.raises(CoreUnavailable, match="gone"):
            await reader.read()


class _Counted:
    """A snapshot that counts how often it is pickled."""

    pickled = 0

    def __init__(self, n: int) -> None:
        self.n = n

    def __reduce__(self) -> tuple[Any, ...]:
        _Counted.pickled += 1
        return _Counted, (self.n,)


async def test_a_snapshot_is_pickled_once_for_all_the_reads_it_answers() -> None:
    current = [_Counted(0)]
    _Counted.pickled = 0
    async with _channel(lambda: current[0]) as (reader, server):
        first = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(10)))
        current[0] = _Counted(1)  # the next tick's snapshot: a new object
        second = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(10)))
    assert [s.n for s in first] == [0] * 10 and [s.n for s in second] == [1] * 10  # type: ignore[attr-defined]
    assert _Counted.pickled == 2 and server.pickles == 2


async def test_a_snapshot_that_failed_to_pickle_is_tried_again_not_cached() -> None:
    class Flaky:
        fail = True

        def __reduce__(self) -> tuple[Any, ...]:
            if Flaky.fail:
                Flaky.fail = False
                raise RuntimeError("not now")
            return str, ("pickled",)

    snapshot = Flaky()
    async with _channel(lambda: snapshot) as (reader, server):
        with pytest.raises(CoreUnavailable, match="did not answer"):
            await reader.read(timeout=0.2)
        assert await reader.read(timeout=5.0) == "pickled"
        assert server.pickles == 1
