"""The version hello with a real HTTP process: one of another install is refused with both versions before anything
of it is unpickled, and a restart from a newer install is refused until the versions agree again.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
from pathlib import Path

import httpx
import pytest

from service.api.wire import CHANNEL, PACKAGE_VERSION, VersionMismatch
from service.daemon import HttpProcess
from service.metrics import Metrics
from tests.api.conftest import Remote, remote_config, trap_frame, wait_for
from tests.api.remote_process import NoController


def _newer_worker(trap: Path | None = None) -> tuple[str, ...]:
    """The worker as a newer install would start it: the real one with another version, or (with ``trap``) one
    that sends its hello and then a pickle that creates ``trap`` if the daemon ever unpickled it."""
    if trap is None:
        return ("-c", "import sys\nimport service.api.wire as wire\nwire.PACKAGE_VERSION = '9.9.9'\n"
                      "from service.api.worker import main\nsys.exit(main(sys.argv[1:]))\n")
    return ("-c", "import socket, sys\nfrom service.api.wire import CHANNEL, Hello, encode_hello\n"
                  "sock = socket.socket(fileno=int(sys.argv[1]))\n"
                  f"sock.sendall(encode_hello(Hello('9.9.9', CHANNEL)) + {trap_frame(trap)!r})\n"
                  "while sock.recv(4096):\n    pass\n")


async def test_an_http_process_of_another_install_is_refused_and_nothing_of_it_unpickled(tmp_path: Path) -> None:
    trap = tmp_path / "unpickled"
    http = HttpProcess(remote_config(), NoController(), Metrics().render_async)
    http.worker_command = _newer_worker(trap)
    try:
        with pytest.raises(VersionMismatch) as refused:
            await http.start()
    finally:
        await http.close()
    assert f"runs hexapod 9.9.9 (channel {CHANNEL}), this process hexapod {PACKAGE_VERSION}" in str(refused.value)
    assert not trap.exists()


async def test_a_restart_from_a_newer_install_is_refused_with_both_versions_until_they_agree(
    remote: Remote, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.ERROR, logger="service.daemon.http_process")
    pid = remote.http.pid
    assert pid is not None
    remote.http.worker_command = _newer_worker()  # an upgrade replaced the files; then the HTTP process dies
    os.kill(pid, signal.SIGKILL)

    def refusals() -> list[logging.LogRecord]:
        return [r for r in caplog.records if "runs hexapod 9.9.9" in r.getMessage()]

    async def refused() -> bool:
        return bool(refusals())

    await wait_for(refused, timeout=60.0, what="the daemon to refuse the newer HTTP process")
    record = refusals()[0]
    assert record.levelno == logging.ERROR and f"this process hexapod {PACKAGE_VERSION}" in record.getMessage()
    assert remote.http.restarts == 0

    remote.http.worker_command = HttpProcess.worker_command  # the versions agree again

    async def back() -> bool:
        if remote.http.restarts < 1:
            return False
        with contextlib.suppress(httpx.TransportError):
            return (await remote.client.get("/readyz")).status_code == 200
        return False

    await wait_for(back, timeout=60.0, what="an HTTP process of the same install to be started and to answer")
