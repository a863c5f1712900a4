"""Fixtures for the console's browser tests: a real `hexapod serve` on the simulator, and Debian's headless chromium
driven by Playwright (never `playwright install`: the browser is the distribution's, `.ci/run` installs it).

The daemon's link goes to a `TcpSimulator` in this process, so a test can jam a drive (`daemon.faults.stall`) and
cause a real tracking-error fault. Everything listens on 127.0.0.1 with ports the OS picked.
"""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from service.sim import TcpSimulator
from tests.net import endpoint, free_port
from tests.served import Served, serve, stop

CHROMIUM = "/usr/bin/chromium"
# As the brief for these tests has them: no GPU, no network of the browser's own, a fresh profile per test.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]
RATE_HZ = 200
# Wide watchdog and staleness margins: a busy CI box stalls processes for tens of milliseconds (tests/e2e).
CONFIG = "[loop]\nwatchdog_ms = 1000\nstale_min_ms = 500\n"
TIMEOUT_MS = 20_000  # generous waits in the browser; none of them is a measurement


@dataclass
class Daemon(Served):
    """A `hexapod serve` process and the simulator it drives."""

    sim: TcpSimulator | None = None

    @property
    def faults(self) -> Any:
        """The simulator's fault injection (`TcpSimulator.faults`)."""
        assert self.sim is not None
        return self.sim.faults


def chromium_or_skip() -> str:
    if not Path(CHROMIUM).exists():
        pytest.skip("needs Debian's chromium package (apt-get install --no-install-recommends chromium)")
    pytest.importorskip("playwright.sync_api", reason="needs playwright (pip install -e '.[test]')")
    return CHROMIUM


@contextlib.contextmanager
def running_daemon(folder: Path, *, extra_config: str = "", token: str | None = None) -> Iterator[Daemon]:
    """`hexapod serve` on a `TcpSimulator`, until the block ends; yields once it is `disabled` with a pose."""
    sim = TcpSimulator().start()
    try:
        served = serve(folder, ["--link", sim.url, "--rate", str(RATE_HZ), "--zenoh-listen", endpoint(free_port())],
                       config=CONFIG + extra_config, token=token)
        daemon = Daemon(served.proc, served.url, served.log, token, sim=sim)
        try:
            yield daemon
        finally:
            stop(daemon)
    finally:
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
        daemon.faults.unstall(drive)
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
