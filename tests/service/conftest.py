"""Fixtures of the controller's tests (tests/service/test_controller*.py): a simulated STM32 on a real pty, and a
controller connected to it, disabled."""

from __future__ import annotations

from collections.abc import AsyncIterator

import pytest

from service.controller import Controller
from service.model import Mode
from service.sim import PtySimulator
from tests.service.controller_helpers import make_controller, wait_until


@pytest.fixture
async def sim() -> AsyncIterator[PtySimulator]:
    s = PtySimulator(seed=3).start()
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture
async def controller(sim: PtySimulator) -> AsyncIterator[Controller]:
    c = make_controller(sim.port)
    await c.start()
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected and disabled")
        yield c
    finally:
        await c.close()
