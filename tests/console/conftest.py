"""Fixtures for the console's browser tests: a real `hexapod serve` on the simulator, and Debian's headless chromium
driven by Playwright (never `playwright install`: the browser is the distribution's, `.ci/run` installs it).

The daemon's link goes to a `TcpSimulator` in this process, so a test can jam a drive (`sim.faults.stall`) and
cause a real tracking-error fault. Everything listens on 127.0.0.1 with ports the OS picked.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from service.sim import TcpSimulator
from tests.net import endpoint, free_port

CHROMIUM = "/usr/bin/chromium"
# As the brief for these tests has them: no GPU, no network of the browser's own, a fresh profile per test.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
START_TIMEOUT_S = 60.0  # a loaded 2-core CI box imports scipy, zenoh and fastapi slowly
RATE_HZ = 200
# Wide watchdog and staleness margins: a busy CI box stalls processes for tens of milliseconds (tests/e2e).
CONFIG = "[loop]\nwatchdog_ms = 1000\nstale_min_ms = 500\n"
TIMEOUT_MS = 20_000  # generous waits in the browser; none of them is a measurement


@dataclass
class Daemon:
    """A `hexapod serve` process and the simulator it drives."""

    url: str
    proc: subprocess.Popen[bytes]
    sim: TcpSimulator
    log: Path
    token: str | None = None
    requests: list[str] = field(default_factory=list)

    def request(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
        """One call of the REST API with the command token if there is one: (status, parsed body)."""
        data = None if body is None else json.dumps(body).encode()
        headers = {"Content-Type": "application/json"}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=20) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read())

    def state(self) -> dict[str, Any]:
        status, state = self.request("GET", "/v1/state")
        assert status == 200, state
        return dict(state)

    def wait(self, check: Any, what: str, timeout: float = 20.0) -> dict[str, Any]:
        """Poll /v1/state until ``check(state)``; fail naming ``what`` after ``timeout`` s (generous)."""
        deadline = time.monotonic() + timeout
        while True:
            state = self.state()
            if check(state):
                return state
            if time.monotonic() > deadline:
                pytest.fail(f"timed out after {timeout} s waiting for {what}; last state mode {state['mode']}, "
                            f"fault {state['fault']}")
            time.sleep(0.05)

    def logs(self) -> str:
        return self.log.read_text(errors="replace")


def chromium_or_skip() -> str:
    if not Path(CHROMIUM).exists():
        pytest.skip("needs Debian's chromium package (apt-get install --no-install-recommends chromium)")
    pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install -e '.[test]')")
    return CHROMIUM


@contextlib.contextmanager
def running_daemon(folder: Path, *, extra_config: str = "", token: str | None = None) -> Iterator[Daemon]:
    """`hexapod serve` on a `TcpSimulator`, until the block ends; yields once it is `disabled` with a pose."""
    sim = TcpSimulator().start()
    proc: subprocess.Popen[bytes] | None = None
    try:
        http_port = free_port()
        config = folder / "hexapod.toml"
        config.write_text(CONFIG + extra_config)
        log = folder / "serve.log"
        argv = [sys.executable, "-m", "service.cli", "serve", "--config", str(config), "--link", sim.url,
                "--rate", str(RATE_HZ), "--http", f"127.0.0.1:{http_port}", "--zenoh-listen", endpoint(free_port())]
        with log.open("wb") as stream:
            proc = subprocess.Popen(argv, stdout=stream, stderr=subprocess.STDOUT)
        daemon = Daemon(f"http://127.0.0.1:{http_port}", proc, sim, log, token)
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            if proc.poll() is not None:
                pytest.fail(f"hexapod serve exited with {proc.returncode}:\n{daemon.logs()}")
            with contextlib.suppress(urllib.error.URLError, ConnectionError):
                status, state = daemon.request("GET", "/v1/state")
                if status == 200 and state["mode"] == "disabled" and state["measured"] is not None:
                    break
            if time.monotonic() > deadline:
                pytest.fail(f"hexapod serve not ready after {START_TIMEOUT_S} s:\n{daemon.logs()}")
            time.sleep(0.1)
        yield daemon
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        sim.stop()


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    """One daemon for the module's tests (each leaves it disabled, with no fault); no tokens."""
    chromium_or_skip()
    with running_daemon(tmp_path_factory.mktemp("console-daemon")) as d:
        yield d


@pytest.fixture
def idle(daemon: Daemon) -> Iterator[Daemon]:
    """The daemon, put back to `disabled` with no fault after the test whatever it did."""
    yield daemon
    for drive in range(6):
        daemon.sim.faults.unstall(drive)
    daemon.request("POST", "/v1/disable")
    if daemon.state()["mode"] == "fault":
        daemon.request("POST", "/v1/reset")
    daemon.wait(lambda s: s["mode"] == "disabled", "the daemon disabled again")


@pytest.fixture
def playwright_driver() -> Iterator[Any]:
    """Playwright, per test: its event loop's executor thread ends with it (the suite checks for threads)."""
    chromium_or_skip()
    from playwright.sync_api import sync_playwright

    driver = sync_playwright().start()
    try:
        yield driver
    finally:
        driver.stop()


@dataclass
class Browser:
    """A page in a fresh chromium profile, with everything it logged and every request it made."""

    page: Any
    errors: list[str]
    requests: list[str]

    def unexpected_errors(self) -> list[str]:
        """Console errors and page errors, but the browser's note of an HTTP status the test provoked
        (401 before the token, 403 for the observe token, 409 and 422 refusals)."""
        return [e for e in self.errors if "Failed to load resource: the server responded with a status" not in e]


@pytest.fixture
def browser_factory(playwright_driver: Any, tmp_path: Path) -> Iterator[Any]:
    """Opens pages: ``browser_factory(width=..., height=..., dark=...)``, each in a profile of its own."""
    contexts: list[Any] = []

    def open_page(*, width: int = 1400, height: int = 1000, dark: bool = False) -> Browser:
        profile = tmp_path / f"profile-{len(contexts)}"
        context = playwright_driver.chromium.launch_persistent_context(
            str(profile), executable_path=CHROMIUM, args=CHROMIUM_FLAGS, headless=True,
            viewport={"width": width, "height": height}, color_scheme="dark" if dark else "light")
        contexts.append(context)
        page = context.new_page()
        page.set_default_timeout(TIMEOUT_MS)
        errors: list[str] = []
        requests: list[str] = []
        page.on("console", lambda m: errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(f"page error: {e}"))
        context.on("request", lambda r: requests.append(r.url))
        return Browser(page, errors, requests)

    try:
        yield open_page
    finally:
        for context in contexts:
            context.close()
        for profile in tmp_path.glob("profile-*"):
            shutil.rmtree(profile, ignore_errors=True)
