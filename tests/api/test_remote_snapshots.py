"""The snapshot channel with a real HTTP process: state reads are answered on the control core's thread, never over
the main channel, and a new HTTP process gets a new snapshot channel.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import threading
from typing import Any

import httpx
import pytest

from tests.api.conftest import Remote, wait_for


async def test_state_reads_are_served_on_the_core_thread_not_by_the_main_channel(
    remote: Remote, monkeypatch: pytest.MonkeyPatch
) -> None:
    controller, server = remote.controller, remote.http._snapshot_server
    assert server is not None
    threads: set[int] = set()

    def snapshot() -> Any:
        threads.add(threading.get_ident())
        return controller.snapshot()

    async def not_here() -> Any:
        raise AssertionError("a state read went over the main channel")

    monkeypatch.setattr(server, "_snapshot", snapshot)
    monkeypatch.setattr(controller, "read_snapshot", not_here)
    replies = await asyncio.gather(*(remote.client.get(path) for path in ("/v1/state", "/v1/pose", "/healthz") * 5))
    assert [r.status_code for r in replies] == [200] * 15
    core: list[int] = []
    await controller.run_on_core(lambda: core.append(threading.get_ident()))
    assert threads == set(core) != {threading.get_ident()}


async def test_a_new_http_process_gets_a_new_snapshot_channel(remote: Remote) -> None:
    first = remote.http._snapshot_server
    assert first is not None and (await remote.client.get("/v1/state")).status_code == 200
    pid = remote.http.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)

    async def replaced() -> bool:
        if remote.http.pid == pid or remote.http.restarts == 0:
            return False
        with contextlib.suppress(httpx.HTTPError):
            return (await remote.client.get("/v1/state")).status_code == 200
        return False

    await wait_for(replaced, timeout=30.0, what="a new HTTP process serving state reads")
    assert remote.http._snapshot_server is not first and first._sock.fileno() == -1  # the old one is closed
