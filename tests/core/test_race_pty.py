"""The enable/disable race against a real `Controller` on the simulated STM32 over a real pty, at 20 Hz so that a
tick (50 ms) is far longer than the commands take: enable, disable, enable again and a goal all land between two
STATEs. Past the first enable's confirmation timeout the robot must still be enabled, on its way to the goal.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator

import pytest

from kinematics import Geometry, Pose
from service.calibration import Calibration
from service.controller import Controller, ControllerSettings
from service.model import Event, EventKind, Mode, Superseded
from service.sim import PtySimulator
from service.trajectory import MotionLimits
from tests.service.test_controller import wait_until

GEOMETRY = Geometry.default()
SETTINGS = ControllerSettings(rate_hz=20, watchdog_ms=500, handshake_timeout=0.3, reconnect_min=0.05,
                              reconnect_max=0.2)
GOAL = Pose.from_xyzrpy(0.006, 0.0, GEOMETRY.home.position[2] + 0.004, 0.0, math.radians(3), 0.0)


@pytest.fixture
async def sim() -> AsyncIterator[PtySimulator]:
    s = PtySimulator(seed=3).start()
    try:
        yield s
    finally:
        s.stop()


@pytest.mark.parametrize("own_thread", [False, True], ids=["callers_loop", "own_thread"])
async def test_enable_disable_enable_and_a_goal_within_one_tick_stay_enabled(sim: PtySimulator,
                                                                             own_thread: bool) -> None:
    c = Controller(sim.port, geometry=GEOMETRY, calibration=Calibration.default(), limits=MotionLimits(),
                   settings=SETTINGS)
    events: list[Event] = []
    c.add_listener(on_event=events.append)
    await c.start(own_thread=own_thread)
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected and disabled")
        first = asyncio.create_task(c.enable())
        await wait_until(lambda: c.mode is Mode.ENABLED, what="the first ENABLE sent")
        await c.disable()
        second = asyncio.create_task(c.enable())
        await wait_until(lambda: c.mode is Mode.ENABLED, what="the second ENABLE sent")
        accepted = await c.submit_goal(GOAL)
        await second  # confirmed
        with contextlib.suppress(Superseded):  # the usual outcome: disabled before a STATE could confirm it
            await first
        await asyncio.sleep(2 * SETTINGS.handshake_timeout)  # past the first enable's timeout
        reasons = [e.data.get("reason") for e in events if e.kind is EventKind.MODE]
        assert "MCU did not confirm ENABLE" not in reasons
        assert [e for e in events if e.kind is EventKind.FAULT] == []
        assert c.mode in (Mode.ENABLED, Mode.MOVING) and sim.mcu.enabled
        await wait_until(lambda: c.mode is Mode.ENABLED, what="the goal reached")
        finished = [e.data for e in events if e.kind is EventKind.GOAL_FINISHED]
        assert finished == [{"id": accepted.id, "result": "arrived"}]
        assert sim.mcu.enabled
    finally:
        await c.close()
