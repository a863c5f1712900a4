"""Fixtures for the API tests: the simulated STM32 on a real pty, the real controller, a real HTTP server; and
(`remote`) the same with the REST API in its own process, as the daemon runs it."""

from __future__ import annotations

import asyncio
import contextlib
import os
import pickle
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from kinematics import Geometry
from service.api import create_app
from service.api.wire import WorkerConfig
from service.calibration import Calibration
from service.controller import Controller, ControllerSettings
from service.daemon import HttpProcess
from service.metrics import Metrics
from service.model import Mode
from service.reconnect import Backoff
from service.sim import PtySimulator
from service.trajectory import MotionLimits
from tests.api.server import serve

TOKEN = "s3cret-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
CONNECT_TIMEOUT_S = 20.0
# The HTTP server shares the event loop with the control loop here, on a CI box that may be loaded: a slower
# rate and wide staleness/watchdog margins keep "the test machine was busy" from latching a fault mid-test.
SETTINGS = ControllerSettings(rate_hz=100, stale_periods=25, watchdog_ms=1000)


@dataclass
class Daemon:
    sim: PtySimulator
    controller: Controller
    app: FastAPI
    url: str
    client: httpx.AsyncClient
    token: str | None


class Trap:
    """Unpickled, it creates the directory ``path``: proof that a pickle was loaded (the version hello's tests)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, ...]:
        return os.mkdir, (str(self.path),)


def trap_frame(path: Path) -> bytes:
    """A `Trap` as a message of the daemon's channel (length, pickle): loading it creates ``path``."""
    body = pickle.dumps(Trap(path))
    return len(body).to_bytes(4, "big") + body


async def wait_for(check: Callable[[], Awaitable[bool]], *, timeout: float, what: str) -> None:
    """Poll `check` until it is true; fail naming `what` after `timeout` seconds (generous: CI may be loaded)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not await check():
        if loop.time() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for: {what}")
        await asyncio.sleep(0.02)


@contextlib.asynccontextmanager
async def running_daemon(token: str | None) -> AsyncIterator[Daemon]:
    """Simulator → controller → app → uvicorn → httpx, torn down in the reverse order."""
    sim = PtySimulator().start()
    try:
        controller = Controller(
            sim.port,
            geometry=Geometry.default(),
            calibration=Calibration.default(),
            limits=MotionLimits(),
            settings=SETTINGS,
        )
        await controller.start()
        try:

            async def connected() -> bool:
                snap = controller.snapshot()
                return snap.mode is Mode.DISABLED and snap.measured is not None

            await wait_for(connected, timeout=CONNECT_TIMEOUT_S, what="controller connected to the simulator")
            app = create_app(controller, token=token)
            async with serve(app) as url, httpx.AsyncClient(base_url=url, timeout=20.0) as client:
                yield Daemon(sim=sim, controller=controller, app=app, url=url, client=client, token=token)
        finally:
            await controller.close()
    finally:
        sim.stop()


@pytest.fixture
async def daemon() -> AsyncIterator[Daemon]:
    async with running_daemon(None) as d:
        yield d


@pytest.fixture
async def daemon_with_token() -> AsyncIterator[Daemon]:
    async with running_daemon(TOKEN) as d:
        yield d


@dataclass
class Remote:
    controller: Controller
    http: HttpProcess
    client: httpx.AsyncClient


def remote_config(port: int = 0, token: str | None = TOKEN) -> WorkerConfig:
    return WorkerConfig(host="127.0.0.1", port=port, token=token, robot="remote-test", geometry=Geometry.default(),
                        log_level="warning", log_format="text")


@pytest.fixture
async def remote() -> AsyncIterator[Remote]:
    # As the daemon runs it: the core on its own thread, state reads on the snapshot channel.
    sim = PtySimulator().start()
    controller = Controller(sim.port, geometry=Geometry.default(), calibration=Calibration.default(),
                            limits=MotionLimits(), settings=SETTINGS)
    http = HttpProcess(remote_config(), controller, Metrics(robot="remote-test").render_async,
                       backoff=Backoff(minimum=0.05, maximum=0.2), ping_interval=0.1, ping_timeout=1.5)
    try:
        await controller.start(own_thread=True)

        async def connected() -> bool:
            return controller.mode is Mode.DISABLED and controller.snapshot().measured is not None

        await wait_for(connected, timeout=CONNECT_TIMEOUT_S, what="controller connected to the simulator")
        await http.start()
        # The command token on every request: with a token configured, reads need one too (issue 14).
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{http.port}", timeout=20.0,
                                     headers=AUTH) as client:
            yield Remote(controller, http, client)
    finally:
        await http.close()
        await controller.close()
        sim.stop()
