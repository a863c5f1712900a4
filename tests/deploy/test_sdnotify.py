"""The sd_notify client against real AF_UNIX datagram sockets bound by the test, as systemd would bind them."""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.sdnotify import Notifier, watchdog_interval


@pytest.fixture
def short_dir() -> Iterator[Path]:
    # AF_UNIX paths are limited to 107 bytes; pytest's tmp_path can be longer than that.
    with tempfile.TemporaryDirectory(prefix="sdn", dir="/tmp") as d:
        yield Path(d)


def bound_socket(address: str | bytes) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(address)
    sock.settimeout(10.0)
    return sock


def test_path_socket_receives_each_message(short_dir: Path) -> None:
    path = short_dir / "notify"
    with bound_socket(str(path)) as server, Notifier(str(path)) as notifier:
        assert notifier.enabled
        assert notifier.ready("serving on 127.0.0.1:8000")
        assert server.recv(4096) == b"READY=1\nSTATUS=serving on 127.0.0.1:8000"
        assert notifier.watchdog()
        assert server.recv(4096) == b"WATCHDOG=1"
        assert notifier.status("link down, reconnecting")
        assert server.recv(4096) == b"STATUS=link down, reconnecting"
        assert notifier.stopping()
        assert server.recv(4096) == b"STOPPING=1"
        assert notifier.notify(STATUS="x", ERRNO=5)
        assert server.recv(4096) == b"STATUS=x\nERRNO=5"


def test_abstract_socket_from_environment() -> None:
    name = f"hexapod-test-{uuid.uuid4().hex}"
    with bound_socket(b"\0" + name.encode()) as server:
        notifier = Notifier.from_environment({"NOTIFY_SOCKET": "@" + name})
        try:
            assert notifier.ready()
            assert server.recv(4096) == b"READY=1"
        finally:
            notifier.close()


def test_from_environment_reads_os_environ(short_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = short_dir / "notify"
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    with bound_socket(str(path)) as server, Notifier.from_environment() as notifier:
        assert notifier.watchdog()
        assert server.recv(4096) == b"WATCHDOG=1"


def test_newline_in_a_value_cannot_inject_an_assignment(short_dir: Path) -> None:
    path = short_dir / "notify"
    with bound_socket(str(path)) as server, Notifier(str(path)) as notifier:
        notifier.status("fault\nREADY=1")
        lines = server.recv(4096).split(b"\n")
        assert lines == [b"STATUS=fault READY=1"]


def test_no_socket_is_a_silent_no_op(monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    notifier = Notifier.from_environment()
    assert not notifier.enabled
    with caplog.at_level(logging.DEBUG, logger="service.sdnotify"):
        assert notifier.ready() is False
        assert notifier.watchdog() is False
        assert notifier.stopping() is False
    assert caplog.records == []
    assert not Notifier("").enabled


def test_failing_send_logs_once_never_raises_and_recovers(
    short_dir: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = short_dir / "notify"  # nobody listens yet: sendto fails with ENOENT
    with caplog.at_level(logging.WARNING, logger="service.sdnotify"), Notifier(str(path)) as notifier:
        assert notifier.watchdog() is False
        assert notifier.watchdog() is False
        assert notifier.ready() is False
        warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1
        assert "sd_notify" in warnings[0].getMessage()
        with bound_socket(str(path)) as server:
            assert notifier.watchdog() is True
            assert server.recv(4096) == b"WATCHDOG=1"


def test_a_receiver_that_does_not_read_never_blocks_the_sender(short_dir: Path) -> None:
    """Once the receiver's queue is full, sends fail at once instead of waiting: the caller is the control loop."""
    path = short_dir / "notify"
    results: list[bool] = []
    with bound_socket(str(path)) as server, Notifier(str(path)) as notifier:
        sender = threading.Thread(target=lambda: results.extend(notifier.watchdog() for _ in range(200)))
        sender.start()
        sender.join(timeout=10.0)
        blocked = sender.is_alive()
        server.close()  # unblocks a sender stuck in sendto, so the test ends either way
        sender.join(timeout=10.0)
        assert not blocked, "notify() blocked on a full receive queue"
        # The queue holds some datagrams (the kernel's limit, not ours to assert), the rest were dropped.
        assert results[0] is True
        assert results[-1] is False
        assert results.index(False) == results.count(True)  # accepted until full, refused from then on

@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({}, None),
        ({"WATCHDOG_USEC": "2000000"}, 2.0),
        ({"WATCHDOG_USEC": "250000"}, 0.25),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "4242"}, 2.0),  # our pid below is 4242
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "4243"}, None),  # meant for another process
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "parent"}, None),
        ({"WATCHDOG_USEC": "two seconds"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "-5"}, None),
        ({"WATCHDOG_USEC": ""}, None),
    ],
)
def test_watchdog_interval(env: dict[str, str], expected: float | None) -> None:
    assert watchdog_interval(env, pid=4242) == expected


def test_watchdog_interval_checks_the_real_pid(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "1500000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert watchdog_interval() == 1.5
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    assert watchdog_interval() is None
