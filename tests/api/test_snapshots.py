"""The snapshot channel (`service.api.snapshots`) on a real SOCK_SEQPACKET socket pair: replies find their
requests, failures stay with their read, a snapshot is encoded once however many reads it answers, and a reply
that holds anything but plain data is refused without loading it."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import pickle
import socket
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import pytest

from service.api.contract import Unavailable
from service.api.snapshots import SnapshotReader, SnapshotServer, decode_plain, encode_plain
from tests.api.conftest import Trap


@contextlib.asynccontextmanager
async def _channel(
    snapshot: Callable[[], Any], encode: Callable[[Any], bytes] = encode_plain
) -> AsyncIterator[tuple[SnapshotReader, SnapshotServer[Any]]]:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    server, reader = SnapshotServer(ours, snapshot, encode), SnapshotReader(theirs)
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
    assert sorted(r["n"] for r in replies) == list(range(40))


async def test_a_snapshot_that_fails_is_a_503_for_that_read_only() -> None:
    fail = [True]

    def snapshot() -> Any:
        if fail[0]:
            fail[0] = False
            raise RuntimeError("no snapshot")
        return {"mode": "fine"}

    async with _channel(snapshot) as (reader, _server):
        with pytest.raises(Unavailable, match="did not answer"):
            await reader.read(timeout=0.2)
        assert await reader.read(timeout=5.0) == {"mode": "fine"}


async def test_a_late_reply_is_dropped_and_the_next_read_gets_its_own() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    try:
        with pytest.raises(Unavailable):
            await reader.read(timeout=0.05)  # nobody answers request 0
        late = ours.recv(64)
        ours.send(late + encode_plain({"n": "stale"}))
        pending = asyncio.create_task(reader.read(timeout=5.0))
        await asyncio.sleep(0.05)
        request = ours.recv(64)
        assert request != late
        ours.send(request + encode_plain({"n": "fresh"}))
        assert await pending == {"n": "fresh"}
    finally:
        reader.close()
        ours.close()


async def test_a_closed_channel_fails_reads_at_once() -> None:
    async with _channel(lambda: {}) as (reader, server):
        pending = asyncio.create_task(reader.read(timeout=30.0))
        await asyncio.sleep(0)
        server.close()  # the daemon's end goes: the pending read and later ones fail now, not in 30 s
        async with asyncio.timeout(5.0):
            with pytest.raises(Unavailable, match="gone"):
                await pending
            with pytest.raises(Unavailable, match="gone"):
                await reader.read()


async def test_a_read_on_a_channel_whose_daemon_end_closed_fails_at_once() -> None:
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    reader = SnapshotReader(theirs)
    reader.start()
    ours.close()  # before the loop has seen the end of the stream: the request's own send fails
    async with asyncio.timeout(5.0):
        with pytest.raises(Unavailable, match="gone"):
            await reader.read()


async def test_a_snapshot_is_encoded_once_for_all_the_reads_it_answers() -> None:
    current = [{"n": 0}]
    encoded: list[Any] = []

    def encode(snapshot: Any) -> bytes:
        encoded.append(snapshot)
        return encode_plain(snapshot)

    async with _channel(lambda: current[0], encode) as (reader, server):
        first = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(10)))
        current[0] = {"n": 1}  # the next tick's snapshot: a new object
        second = await asyncio.gather(*(reader.read(timeout=5.0) for _ in range(10)))
    assert [s["n"] for s in first] == [0] * 10 and [s["n"] for s in second] == [1] * 10
    assert encoded == [{"n": 0}, {"n": 1}] and server.encodes == 2


async def test_a_snapshot_that_failed_to_encode_is_tried_again_not_cached() -> None:
    fail = [True]

    def encode(snapshot: Any) -> bytes:
        if fail[0]:
            fail[0] = False
            raise RuntimeError("not now")
        return encode_plain(snapshot)

    snapshot = {"mode": "disabled"}
    async with _channel(lambda: snapshot, encode) as (reader, server):
        with pytest.raises(Unavailable, match="did not answer"):
            await reader.read(timeout=0.2)
        assert await reader.read(timeout=5.0) == snapshot
        assert server.encodes == 1


async def test_a_state_holding_an_object_is_refused_unloaded_and_the_next_read_goes_on(tmp_path: Path) -> None:
    # What a numpy number in the state would be: a class to import. It must fail that read, not load numpy.
    trap = tmp_path / "unpickled"
    states = iter([{"x": Trap(trap)}, {"x": 1.5}])
    async with _channel(lambda: next(states), lambda state: pickle.dumps(state)) as (reader, _server):
        with pytest.raises(Unavailable, match=r"unreadable state.*plain data only"):
            await reader.read(timeout=5.0)
        assert await reader.read(timeout=5.0) == {"x": 1.5}
    assert not trap.exists()


def test_plain_data_round_trips_exactly() -> None:
    state = {"a": [1, -0.0, float("inf"), None, True], "b": {"c": "é", "d": 1e-300}, "e": 0.1 + 0.2}
    back = decode_plain(encode_plain(state))
    assert repr(back) == repr(state)
    with pytest.raises(pickle.UnpicklingError, match=r"builtins\.range"):
        decode_plain(pickle.dumps(range(3)))
