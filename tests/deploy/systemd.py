"""`hexapod serve` as systemd runs it, for the tests/deploy/test_serve_*.py tests: the systemd side of sd_notify
(`NotifySocket`, `$WATCHDOG_USEC`), the daemon as a child process (`Served`, started by the `serve` fixture, its
link to the `sim` fixture's simulated STM32 over TCP), the shipped unit's settings, and polling.

The fixtures reach tests/deploy through conftest.py; tests elsewhere import them from here by name.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import httpx
import pytest

from service.sim import TcpSimulator
from tests.net import free_port

REPO = Path(__file__).resolve().parents[2]
UNIT = REPO / "deploy" / "hexapod.service"
PATCHED_SERVE = Path(__file__).with_name("patched_serve.py")

# $WATCHDOG_USEC for every test: 1 s, so the daemon pings every 0.25 s and a stall shows within a second.
WATCHDOG_S = 1.0
START_TIMEOUT_S = 60.0  # the unit's TimeoutStartSec

T = TypeVar("T")


def unit_seconds(key: str) -> float:
    """A plain-seconds setting of the shipped unit, e.g. TimeoutStopSec, so the tests hold the daemon to it."""
    m = re.search(rf"^{key}=(\d+)\s*$", UNIT.read_text(), re.MULTILINE)
    assert m, f"{UNIT} has no {key}= in plain seconds"
    return float(m.group(1))


def unit_environment() -> dict[str, str]:
    """The variables the shipped unit's Environment= lines set."""
    pairs = re.findall(r"^Environment=(\w+)=(\S*)\s*$", UNIT.read_text(), re.MULTILINE)
    return dict(pairs)


def eventually(fn: Callable[[], T | None], timeout: float, what: str) -> T:
    deadline = time.monotonic() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(0.05)


def probe_tcp(port: int) -> str:
    """ "accepts" if 127.0.0.1:`port` takes a connection right now, else why not."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return "accepts"
    except OSError as exc:
        return f"refused: {exc}"


def hexapod_command() -> list[str]:
    """The console script systemd's ExecStart runs, from the venv running the tests."""
    exe = Path(sys.executable).with_name("hexapod")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "service.cli"]


class NotifySocket:
    """The systemd side of sd_notify: a bound datagram socket, read at once by a thread, as PID 1 reads it.

    Reading promptly matters: Linux queues only a few datagrams per socket, and a daemon whose pings are not
    read would see its sends refused, which is not what happens under systemd.
    """

    def __init__(self) -> None:
        # AF_UNIX paths are limited to 108 bytes; pytest's tmp_path can be longer than that.
        self._dir = tempfile.mkdtemp(prefix="hx-notify-")
        self.path = os.path.join(self._dir, "notify.sock")
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(self.path)
        self._sock.settimeout(0.1)
        self._lock = threading.Lock()
        self._messages: list[tuple[float, dict[str, str]]] = []  # (monotonic receive time, fields)
        self._closing = threading.Event()
        # Run by the reader the moment a READY=1 arrives; what it returns is stored as the message's "_probe".
        self.on_ready: Callable[[], str] | None = None
        self._thread = threading.Thread(target=self._read, name="notify-socket", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._closing.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            if fields.get("READY") == "1" and self.on_ready is not None:
                fields["_probe"] = self.on_ready()
            with self._lock:
                self._messages.append((time.monotonic(), fields))

    @property
    def messages(self) -> list[tuple[float, dict[str, str]]]:
        with self._lock:
            return list(self._messages)

    def wait_for(
        self, key: str, value: str | None = None, timeout: float = 10.0, after: float | None = None
    ) -> dict[str, str]:
        """The first message with `key` (equal to `value` if given) received after `after` (default: now)."""
        start = time.monotonic() if after is None else after

        def found() -> dict[str, str] | None:
            for fields in self.since(start):
                if key in fields and (value is None or fields[key] == value):
                    return fields
            return None

        try:
            return eventually(found, timeout, f"{key}={value or '*'} on the notify socket")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; last messages: {[f for _, f in self.messages[-5:]]}") from None

    def since(self, t: float) -> list[dict[str, str]]:
        return [f for when, f in self.messages if when >= t]

    def close(self) -> None:
        self._closing.set()
        self._thread.join(timeout=5)
        self._sock.close()
        with contextlib.suppress(OSError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            os.rmdir(self._dir)


def pings(messages: list[dict[str, str]]) -> int:
    return sum(1 for m in messages if m.get("WATCHDOG") == "1")


@dataclass
class Served:
    """One running `hexapod serve` child process."""

    proc: subprocess.Popen[bytes]
    base_url: str
    notify: NotifySocket
    stderr_path: Path
    http: httpx.Client = field(init=False)

    def __post_init__(self) -> None:
        self.http = httpx.Client(base_url=self.base_url, timeout=5.0)

    @property
    def port(self) -> int:
        return int(self.base_url.rsplit(":", 1)[1])

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def state(self) -> dict[str, Any]:
        r = self.http.get("/v1/state")
        assert r.status_code == 200, r.text
        return dict(r.json())

    def post(self, path: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        r = self.http.post(path, json=body)
        assert r.status_code in (200, 202), f"POST {path}: {r.status_code} {r.text}"
        return dict(r.json())

    def ready(self) -> dict[str, str]:
        return self.notify.wait_for("READY", "1", timeout=START_TIMEOUT_S, after=0.0)

    def signal(self, sig: signal.Signals) -> float:
        self.proc.send_signal(sig)
        return time.monotonic()

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"daemon still running {timeout:.1f} s later; stderr:\n{self.stderr()}") from None

    def log_has(self, text: str, timeout: float = 5.0) -> str:
        return eventually(lambda: text if text in self.stderr() else None, timeout, f"{text!r} in the log")


@pytest.fixture
def sim() -> Iterator[TcpSimulator]:
    with TcpSimulator() as s:
        yield s


@pytest.fixture
def serve(tmp_path: Path) -> Iterator[Callable[..., Served]]:
    """Start `hexapod serve` (or `patched_serve.py serve` with `patched=True`) with the given extra flags."""
    started: list[Served] = []

    def start(*args: str, link: str | None = None, patched: bool = False, env: dict[str, str] | None = None,
              http_port: int | None = None, zenoh: bool = True) -> Served:
        notify = NotifySocket()
        port = free_port() if http_port is None else http_port
        notify.on_ready = lambda: probe_tcp(port)
        cmd = [sys.executable, str(PATCHED_SERVE)] if patched else hexapod_command()
        cmd += ["serve", "--http", f"127.0.0.1:{port}"]
        if link is not None:
            cmd += ["--link", link]
        cmd += ["--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"] if zenoh else ["--no-zenoh"]
        cmd += list(args)
        child_env = {k: v for k, v in os.environ.items() if k not in ("WATCHDOG_PID", "LISTEN_FDS")}
        child_env |= {"NOTIFY_SOCKET": notify.path, "WATCHDOG_USEC": str(int(WATCHDOG_S * 1e6))} | (env or {})
        stderr_path = tmp_path / f"serve-{len(started)}.log"
        with stderr_path.open("wb") as err:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=child_env,
                                    cwd=tmp_path)
        served = Served(proc, f"http://127.0.0.1:{port}", notify, stderr_path)
        started.append(served)
        return served

    yield start
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait(timeout=10)
        s.http.close()
        s.notify.close()


def child_pids(pid: int) -> list[int]:
    found: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        found += [int(c) for c in (task / "children").read_text().split()]
    return found
