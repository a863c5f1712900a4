"""The daemon's controller: the public face of the control core (`service.core`), callable from any thread.

The core (`ControlCore`: mode machine, commander, safety monitor, the link's session) lives on one event loop: the
caller's (`start()`), or with `start(own_thread=True)` a loop of its own on a thread of its own, so that the HTTP
server's work and its share of the GIL do not sit between a STATE and its SETPOINT (docs/performance.md). The
public coroutines may be awaited from any loop: they hop over with `run_coroutine_threadsafe`. A goal is planned
on the caller's thread from the basis the core publishes after every tick and installed in one callback on the
core's loop if no command came since it was planned (its generation is still the newest); otherwise it is planned
again there, on a worker thread, under a lock. Listeners are called on the core's thread.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import inspect
import time
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

from kinematics import Geometry, Pose
from service.calibration import Calibration
from service.core.commands import Commands
from service.core.core import ControlCore
from service.core.listeners import Listeners
from service.core.planning import GoalAsk, Planned, plan_goal, warm_up
from service.core.runner import CoreRunner, pin_thread
from service.core.settings import ControllerSettings
from service.core.supervisor import HandshakeError, LinkSupervisor
from service.model import ControllerError, Event, GoalAccepted, Mode, StateSnapshot
from service.trajectory import MotionLimits

__all__ = ["Controller", "ControllerSettings", "HandshakeError", "pin_thread"]

T = TypeVar("T")

_DEFAULTS = ControllerSettings()


def _settle(target: concurrent.futures.Future[T], source: asyncio.Future[T]) -> None:
    """Give `target`, already running, the outcome of `source` (a task's done callback)."""
    if source.cancelled():
        target.set_exception(ControllerError("the control core stopped before the goal was installed"))
    elif (exc := source.exception()) is not None:
        target.set_exception(exc)
    else:
        target.set_result(source.result())


class Controller:
    """Owns the link to the MCU, the mode machine and the control loop. See docs/architecture.md."""

    def __init__(
        self,
        url: str,
        *,
        geometry: Geometry,
        calibration: Calibration,
        limits: MotionLimits,
        settings: ControllerSettings = _DEFAULTS,
    ) -> None:
        self.robot = settings.robot
        self.geometry = geometry
        self.calibration = calibration
        self.settings = settings
        self.period = 1.0 / settings.rate_hz
        self._listeners = Listeners()
        self.core = ControlCore(url, geometry=geometry, calibration=calibration, limits=limits, settings=settings,
                                listeners=self._listeners)
        self.commands = Commands(self.core)
        self._supervisor = LinkSupervisor(self.core)
        self._runner = CoreRunner(f"hexapod-{self.robot}")
        self._task: asyncio.Task[None] | None = None
        self._closed = False

    # ------------------------------------------------------------------ what it shows

    @property
    def url(self) -> str:
        return self.core.url

    @url.setter
    def url(self, value: str) -> None:
        """The link URL; set before `start` (the daemon resolves ``sim://`` to its simulator's pty)."""
        self.core.url = value

    @property
    def limits(self) -> MotionLimits:
        return self.core.limits

    @property
    def mode(self) -> Mode:
        return self.core.modes.mode

    @property
    def last_goal_latency(self) -> tuple[float, float] | None:
        """(request → first SETPOINT, planning) of the last goal, s."""
        return self.core.goals.last_latency

    def snapshot(self) -> StateSnapshot:
        return self.core.snapshot

    async def read_snapshot(self) -> StateSnapshot:
        """`snapshot()` as the REST API's interface has it (async: there, it may be a call to this process)."""
        return self.core.snapshot

    def is_healthy(self, max_age: float) -> bool:
        """True while the loop does its job: STATE frames handled within `max_age` s, or the link supervisor
        retrying (disconnected) or holding a fault. A control loop that stopped handling frames is not healthy."""
        if self._task is None or self._task.done() or not self._runner.alive:
            return False
        if self.mode in (Mode.DISCONNECTED, Mode.FAULT):
            return True
        return time.monotonic() - self.core.last_state < max_age

    def add_listener(
        self,
        *,
        on_state: Callable[[StateSnapshot], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> Callable[[], None]:
        """Called on the core's thread after every tick (`on_state`) and on every event; must be quick and must
        not raise (a listener that raises is logged and dropped). Returns the function that removes them."""
        return self._listeners.add(on_state, on_event)

    def add_latency_observer(self, observer: Callable[[float], None]) -> None:
        """Called with every response latency (STATE received → SETPOINT written), in seconds."""
        self._listeners.latency.append(observer)

    # ------------------------------------------------------------------ lifecycle

    async def start(
        self, *, own_thread: bool = False, fifo_priority: int | None = None, cpu: int | None = None
    ) -> None:
        """Start connecting (in the background). Never moves the robot: drives stay off until `enable()`.

        `own_thread`: run the link and the loop on a new thread with its own event loop instead of the caller's.
        `fifo_priority`: with `own_thread`, SCHED_FIFO for that thread alone at this priority (without the
        privilege, a warning). `cpu`: with `own_thread`, pin that thread to this CPU.
        """

        warm_up(self.geometry, self.limits)  # here, before the link: the first goal is then as quick as any

        def main(loop: asyncio.AbstractEventLoop) -> None:
            self.core.loop = loop
            self._task = loop.create_task(self._supervisor.run(), name=f"hexapod-{self.robot}-link")

        if own_thread:
            self._runner.start_thread(main, fifo_priority=fifo_priority, cpu=cpu,
                                      event_loop=self.settings.event_loop)
        else:
            self._runner.start_here(main)

    async def close(self) -> None:
        """Drives off, link closed (and the core's thread stopped, if it has one). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        await self._on_core(self._close)
        await self._runner.stop()

    async def _close(self) -> None:
        self._supervisor.closing = True
        if self.core.outbox.sendable:
            await self.commands.disable()
            await asyncio.sleep(0.02)  # let the DISABLE reach the wire before the fd goes away
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    # ------------------------------------------------------------------ commands

    async def run(self, name: str, **arguments: Any) -> Any:
        """Run the core's command `name` (a coroutine of `service.core.commands.Commands`) on the core's loop: how
        the daemon runs a declared command (`service.commands`) that has no method of its own here.

        Raises:
            ValueError: no such command (a bug: a declaration without its command on the core).
        """
        command = getattr(self.commands, name, None) if not name.startswith("_") else None
        if command is None or not inspect.iscoroutinefunction(command):
            raise ValueError(f"the control core has no command {name!r}")
        result: Any = await self._on_core(lambda: command(**arguments))
        return result

    async def enable(self) -> None:
        await self.run("enable")

    async def disable(self) -> None:
        await self.run("disable")

    async def stop(self) -> None:
        await self.run("stop")

    async def reset(self) -> None:
        await self.run("reset")

    async def set_limits(self, limits: MotionLimits) -> None:
        """New motion limits (a reload), applied on the core's loop; plans made under the old ones are refused."""

        async def apply() -> None:
            self.commands.set_limits(limits)

        await self._on_core(apply)

    async def run_on_core(self, fn: Callable[[], None]) -> None:
        """Call ``fn`` on the control core's event loop (its thread, with `own_thread`), and return after it has run."""

        async def call() -> None:
            fn()

        await self._on_core(call)

    async def submit_goal(
        self, pose: Pose, *, duration: float | None = None, relative: bool = False
    ) -> GoalAccepted:
        requested = time.perf_counter()
        ask = GoalAsk(pose, duration, relative)
        planned = None
        if self._runner.thread is not None and not self._runner.on_core_loop():
            # Plan right here from the basis the core published at its last tick, and hand the core only the
            # result: a plan on the core's behalf would cost two more hand-overs between threads on the way to the
            # first SETPOINT (docs/performance.md).
            planned = plan_goal(self.geometry, self.core.basis, *ask, self.core.lead.seconds)
        if planned is None:  # no thread of its own, or a basis that was not enabled: the core's own way
            return await self._on_core(lambda: self.commands.plan_and_install(ask, requested))
        return await self._hand_over(planned, requested)

    async def _hand_over(self, planned: Planned, requested: float) -> GoalAccepted:
        """Hand the core `planned` in one callback, which installs it or has it planned again there. Not a
        coroutine on the core's loop: its task would start a turn of that loop later, often after a whole tick."""
        loop = self.core.loop
        assert loop is not None
        self._check_core_alive()
        result: concurrent.futures.Future[GoalAccepted] = concurrent.futures.Future()

        def take() -> None:
            if result.set_running_or_notify_cancel():
                self.commands.take(planned, requested).add_done_callback(lambda done: _settle(result, done))

        loop.call_soon_threadsafe(take)
        return await asyncio.wrap_future(result)

    async def _on_core(self, fn: Callable[[], Coroutine[Any, Any, T]]) -> T:
        loop = self.core.loop
        if loop is None or self._runner.on_core_loop():
            return await fn()
        self._check_core_alive()
        return await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(fn(), loop))

    def _check_core_alive(self) -> None:
        if not self._runner.alive:
            raise ControllerError("the control core's thread has stopped")
