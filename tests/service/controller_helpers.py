"""What the controller's tests share: a controller on the simulated STM32 over a real pty, and ways to watch it."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable

import numpy as np

from kinematics import Geometry, Pose
from service.calibration import Calibration
from service.controller import Controller, ControllerSettings
from service.core.commander import Advance, Command
from service.model import Event, EventKind, Mode, StateSnapshot
from service.sim import PtySimulator
from service.trajectory import MotionLimits

__all__ = ["GEOMETRY", "SETTINGS", "Recorder", "enabled_on_its_own_thread", "make_controller", "pose_error",
           "record_setpoints", "wait_until"]

GEOMETRY = Geometry.default()
SETTINGS = ControllerSettings(rate_hz=250, watchdog_ms=100, reconnect_min=0.05, reconnect_max=0.2)


async def wait_until(predicate: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.01)


def make_controller(url: str, settings: ControllerSettings = SETTINGS) -> Controller:
    return Controller(
        url, geometry=GEOMETRY, calibration=Calibration.default(), limits=MotionLimits(), settings=settings
    )


class Recorder:
    def __init__(self, controller: Controller) -> None:
        self.states: list[StateSnapshot] = []
        self.events: list[Event] = []
        self.remove = controller.add_listener(on_state=self.states.append, on_event=self.events.append)

    def kinds(self) -> list[EventKind]:
        return [e.kind for e in self.events]


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position error in mm, largest angle error in degrees)."""
    d = a.xyzrpy() - b.xyzrpy()
    return float(np.linalg.norm(d[:3]) * 1000), float(np.degrees(np.max(np.abs(d[3:]))))




def record_setpoints(controller: Controller) -> list[tuple[float, float, np.ndarray]]:
    """Every SETPOINT the core sends from now on, as computed (before the wire's 0.01° rounding, which can make
    the first step of a path from rest equal to the hold): the MCU time of the STATE it answers, the path clock it
    was computed at, its angles. The commander moves on exactly when one has gone out."""
    commander = controller.core.commander
    written: list[tuple[float, float, np.ndarray]] = []
    advance = commander.advance

    def recording_advance(command: Command) -> Advance:
        written.append((command.t, command.clock, np.array(command.angles)))
        return advance(command)

    commander.advance = recording_advance  # type: ignore[method-assign]
    return written



@contextlib.asynccontextmanager
async def enabled_on_its_own_thread(sim: PtySimulator) -> AsyncIterator[Controller]:
    """A controller with its core on its own thread, enabled, and past a tick that published its state."""
    c = make_controller(sim.port)
    await c.start(own_thread=True)
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected and disabled")
        await c.enable()
        await wait_until(lambda: c.core.basis.mode is Mode.ENABLED, what="a tick while enabled")
        yield c
    finally:
        await c.close()
