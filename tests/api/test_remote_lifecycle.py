"""The HTTP process's life under the daemon (`service.daemon.HttpProcess`): a dead or hung one is replaced on the
same port, it ignores SIGTERM and leaves when the daemon closes the socket, and a taken port is an OSError naming it.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import socket

import httpx
import pytest

from service.daemon import HttpProcess
from service.metrics import Metrics
from tests.api.conftest import Remote, remote_config, wait_for
from tests.api.remote_process import NoController, alive


@pytest.mark.parametrize(
    ("sig", "what"),
    [(signal.SIGKILL, "dead"), (signal.SIGSTOP, "hung")],  # stopped, it answers no ping
    ids=["dead", "hung"],
)
async def test_a_dead_or_hung_http_process_is_replaced_on_the_same_port(
    remote: Remote, sig: signal.Signals, what: str
) -> None:
    old_pid, port = remote.http.pid, remote.http.port
    assert old_pid is not None
    os.kill(old_pid, sig)

    async def back() -> bool:
        if remote.http.restarts < 1:
            return False
        with contextlib.suppress(httpx.TransportError):
            return (await remote.client.get("/healthz")).status_code == 200
        return False

    await wait_for(back, timeout=30.0, what=f"the {what} HTTP process to be replaced and to answer")
    assert remote.http.port == port and remote.http.pid != old_pid and not alive(old_pid)


async def test_the_http_process_ignores_sigterm_and_leaves_when_the_socket_closes(remote: Remote) -> None:
    pid = remote.http.pid
    assert pid is not None
    os.kill(pid, signal.SIGTERM)  # as `systemctl kill` would: the daemon decides the order
    await asyncio.sleep(0.5)
    assert (await remote.client.get("/healthz")).status_code == 200
    process = remote.http._process
    assert process is not None
    await remote.http.close()
    # Exit status 0: it left on its own when the socket closed, not killed after the 5 s grace.
    assert process.returncode == 0 and not alive(pid)
    with pytest.raises(httpx.ConnectError):
        await remote.client.get("/healthz")


async def test_a_taken_port_is_an_oserror_naming_it() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        http = HttpProcess(remote_config(port=port), NoController(), Metrics().render_async)
        with pytest.raises(OSError, match=f"127.0.0.1:{port}"):
            await http.start()
        await http.close()
