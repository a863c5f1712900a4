"""`ControlCore` driven entirely in memory: one event loop with a virtual clock, a fake link, a real `HostSession`
and a real `SimulatedMCU` talking through the real codec. No pty, no thread, no wall-clock waits.

Time passes only in `pump`: each tick hands the MCU the frames the host wrote since the last tick, moves it one
period on, sends its replies and its STATE to `core.on_data`, and moves the loop's clock one period on, so the
timeouts (`enable`'s and `reset`'s confirmations, the stale-MCU and dead-link timers) fire after a known number of
ticks. The core's modules (`service.core.*`) read `time.monotonic()` for those timers: for the harness's life they
read the loop's clock instead, so a silent MCU is noticed in virtual time too.

The link is the real `service.core.supervisor.LinkSupervisor`'s (HELLO → reply → CONFIG + DISABLE → first STATE
→ `core.connected`, its liveness timers, then wait for the link to be lost, `link_lost`, a pause, again), over
an in-memory link, with a fixed pause instead of the jittered backoff so that runs repeat exactly.

`wire` (tests/core/wire.py) is the MCU's end, with the wire faults. Every frame the host writes is decoded again
and recorded (`Written`) with the core's mode at that moment; the events, the command tasks and, tick by tick, the
MCU's time on the core and whether the core and the MCU have the drives on are recorded too, for the invariants.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import time
from collections.abc import Callable
from typing import Any
from unittest import mock

import numpy as np

from kinematics import Geometry, Pose
from protocol import Message, Setpoint, codec
from service.calibration import Calibration
from service.core.commands import Commands
from service.core.core import ControlCore
from service.core.listeners import Listeners
from service.core.planning import Planned, plan_goal
from service.core.settings import ControllerSettings
from service.core.supervisor import LinkSupervisor
from service.model import Event, GoalAccepted, Mode
from service.sim import SimulatedMCU
from service.trajectory import MotionLimits
from tests.core.memlink import FakeLink, FixedBackoff, VirtualClockLoop, _LoopTime
from tests.core.records import (
    WIRE_STEP,
    Applied,
    CommandRun,
    EventRecord,
    Written,
    applied_violations,
    setpoint_violations,
)
from tests.core.wire import McuWire

__all__ = ["SETTINGS", "WIRE_STEP", "Applied", "CommandRun", "CoreHarness", "EventRecord", "FakeLink",
           "VirtualClockLoop", "Written", "applied_violations", "setpoint_violations"]

SETTINGS = ControllerSettings(rate_hz=100, watchdog_ms=100, handshake_timeout=0.2, reconnect_min=0.05,
                              reconnect_max=0.2)
# Loop turns after each tick: a command's task resumes a few callbacks after the future it waits on is set
# (shield → wait_for → task), and each turn runs one layer of them.
_TURNS = 8


class CoreHarness:
    """A `ControlCore` and a `SimulatedMCU` on one `VirtualClockLoop`. Call `close()` when done.

    Args:
        settings: the core's settings (default `SETTINGS`: 100 Hz, a 0.2 s confirmation timeout).
        geometry, calibration, limits: the core's (defaults: the shipped ones).
        mcu: the device (default: a `SimulatedMCU` without ADC noise, so that runs repeat exactly).
    """

    def __init__(self, settings: ControllerSettings = SETTINGS, *, geometry: Geometry | None = None,
                 calibration: Calibration | None = None, limits: MotionLimits | None = None,
                 mcu: SimulatedMCU | None = None) -> None:
        self.settings = settings
        self.period = 1.0 / settings.rate_hz
        self.loop = VirtualClockLoop()
        self._patches = contextlib.ExitStack()
        clock = _LoopTime(self.loop)
        for name, module in list(sys.modules.items()):
            if name.startswith("service.core.") and getattr(module, "time", None) is time:
                self._patches.enter_context(mock.patch.object(module, "time", clock))
        try:
            self.core = core = ControlCore("mem://", geometry=geometry or Geometry.default(),
                                           calibration=calibration or Calibration.default(),
                                           limits=limits or MotionLimits(), settings=settings, listeners=Listeners())
        except BaseException:
            self._patches.close()
            self.loop.close()
            raise
        core.loop = self.loop
        self.core_commands = Commands(core)
        self.supervisor = LinkSupervisor(core, open_link=self._open_link,
                                         backoff=FixedBackoff(settings.reconnect_min, settings.reconnect_max))
        self.link: FakeLink | None = None
        self.mcu = mcu if mcu is not None else SimulatedMCU(noise_counts=0.0)
        self.wire = McuWire(self.mcu, settings.codec)
        self._tap = codec(settings.codec)[0]
        self.tick = 0
        self.written: list[Written] = []
        self.events: list[EventRecord] = []
        self.commands: list[CommandRun] = []
        self.timeline: list[tuple[int, Mode, bool]] = []  # after each tick: (tick, the core's mode, MCU enabled)
        self.applied: list[Applied] = []  # after each tick: what the MCU's drives were driven to
        # After each frame, from a session's first STATE on: (session number, its timeline, core.mcu_time_us).
        self.mcu_times: list[tuple[int, int, int | None]] = []
        self.sessions = 0  # links opened so far (each with a HostSession of its own): the number of the current one
        self._runs: dict[asyncio.Task[Any], CommandRun] = {}
        self._drives_before = 0
        self._timing_out: int | None = None  # the generation whose timeout is being handled
        self._landing: list[str] = []  # commands to start with the next tick's frames
        self._supervisor: asyncio.Task[None] | None = None
        core.listeners.add(on_event=self._on_event)
        decider = core.decider
        drives_changed, command = decider.drives_changed, decider.command

        def track() -> None:  # which command took which generation, seen from inside the core
            run = self._current_run()
            if run is not None and run.generation is None:
                run.generation = decider.generation

        def tracked_drives(why: str) -> list[Any]:
            self._drives_before = decider.drives
            effects = drives_changed(why)
            track()
            return effects

        on_timeout = core.waits._on_timeout

        def timing_out(generation: int) -> None:  # a timeout's effects are its command's, though no task runs
            self._timing_out = generation
            try:
                on_timeout(generation)
            finally:
                self._timing_out = None

        def tracked_command() -> int:
            generation = command()
            track()
            return generation

        decider.drives_changed = tracked_drives  # type: ignore[method-assign]
        decider.command = tracked_command  # type: ignore[method-assign]
        core.waits._on_timeout = timing_out

    def _open_link(self, url: str, baud: int, on_data: Callable[[bytes, float], None],
                   on_lost: Callable[[Exception | None], None]) -> FakeLink:
        self.sessions += 1
        self.link = FakeLink(self, on_data, on_lost)
        return self.link

    # ------------------------------------------------------------------ the link

    def host_wrote(self, data: bytes) -> None:
        """The core wrote `data` (one frame: the session encodes one per call): queue it and record what it was."""
        self.wire.to_mcu(data)
        self._tap.feed(data)
        core = self.core
        for frame in self._tap:
            self.written.append(Written(self.tick, frame, core.modes.mode, core.decider.drives,
                                        tuple(core.commander.angles.tolist()), core.limits.drive_speed))

    def sent(self, kind: type[Message], since: int = 0) -> list[Written]:
        """The frames of type `kind` the host wrote at or after tick `since`."""
        return [w for w in self.written if isinstance(w.frame.message, kind) and w.tick >= since]

    def setpoint_angles(self, since: int = 0) -> list[np.ndarray]:
        """The angles (rad, as on the wire) of the SETPOINTs the host wrote at or after tick `since`."""
        return [np.array(w.frame.message.angles) for w in self.sent(Setpoint, since)
                if isinstance(w.frame.message, Setpoint)]

    def connect(self, max_ticks: int = 100) -> None:
        """Start the supervisor and pump until the core is connected and DISABLED (AssertionError if it is not)."""
        self._supervisor = self.loop.create_task(self.supervisor.run(), name="supervisor")
        self.pump_until(lambda: self.core.modes.mode is Mode.DISABLED, max_ticks, "connected")

    @property
    def connections(self) -> int:
        """Handshakes completed."""
        return self.core.reconnects + (1 if self.core.mcu_time_us is not None else 0)

    # ------------------------------------------------------------------ time

    def pump(self, ticks: int = 1) -> None:
        """Let `ticks` MCU periods pass (see the module's docstring)."""
        self.loop.run_until_complete(self._pump(ticks))

    def pump_until(self, predicate: Callable[[], bool], max_ticks: int, what: str = "the condition") -> int:
        """Pump until `predicate()`; the ticks it took. Raises AssertionError after `max_ticks`."""
        for n in range(max_ticks + 1):
            if predicate():
                return n
            self.pump()
        raise AssertionError(f"{what} not reached within {max_ticks} ticks")

    def settle(self) -> None:
        """Let the loop run what is ready (commands' tasks) without time passing."""
        self.loop.run_until_complete(self._turns())

    async def _turns(self) -> None:
        for _ in range(_TURNS):
            await asyncio.sleep(0)

    async def _pump(self, ticks: int) -> None:
        for _ in range(ticks):
            self._one_tick()
            await self._turns()
            self.timeline.append((self.tick, self.core.modes.mode, self.mcu.enabled))
            self.applied.append(Applied(self.tick, self.mcu.enabled, self.mcu.servos.targets.copy(),
                                        self.wire.setpoints_lost, self.core.limits.drive_speed))

    def _one_tick(self) -> None:
        self.tick += 1
        arrived = self.wire.tick(round(self.period * 1e9))
        self.loop.advance(self.period)
        while self._landing:
            self._create(self._landing.pop(0))
        self.deliver(arrived)

    def deliver(self, arrived: list[bytes]) -> None:
        """Hand `arrived` to the link's reader as the link would: held back while the core has reading paused."""
        link = self.link
        if link is None or not link.is_open:
            return
        for data in link.take(arrived):
            link.on_data(data, time.perf_counter())
            session = self.core.outbox.session
            if session is not None and session.time_us is not None:
                self.mcu_times.append((self.sessions, session.time_us, self.core.mcu_time_us))

    # ------------------------------------------------------------------ commands and goals

    def start(self, name: str, *, now: bool = True) -> CommandRun:
        """Run `core.<name>()` (enable, disable, stop, reset) as a task, as far as it goes at once. With `now`
        False, after one tick instead: it lands with that tick's frames, ahead of the tasks they wake (as a command
        from another thread, already queued on the loop when the frames are read, does)."""
        if not now:
            self._landing.append(name)
            self.pump()
            return self.commands[-1]
        run = self._create(name)
        self.settle()
        return run

    def _create(self, name: str) -> CommandRun:
        task = self.loop.create_task(getattr(self.core_commands, name)(), name=f"core.{name}")
        run = self._runs[task] = CommandRun(name, task, self.tick)
        self.commands.append(run)
        return run

    def finish(self, run: CommandRun, max_ticks: int = 200) -> BaseException | None:
        """Pump until `run` is done; its exception (None if it returned)."""
        self.pump_until(run.task.done, max_ticks, f"core.{run.name}() finishing")
        return run.task.exception()

    def plan(self, pose: Pose, duration: float | None = None, relative: bool = False) -> Planned | None:
        """`plan_goal` from the basis the core published at its last tick, as `Controller.submit_goal` does."""
        core = self.core
        return plan_goal(core.geometry, core.basis, pose, duration, relative, core.lead.seconds)

    def submit(self, planned: Planned | None) -> GoalAccepted | None:
        """Install `planned` as `Controller`'s install callback does, if `core_commands.usable`. Raises its refusal."""
        if planned is None or not self.core_commands.usable(planned):
            return None
        return self.core_commands.install(planned, time.perf_counter())

    def install_trajectory(self, trajectory: Any) -> GoalAccepted:
        """Install `trajectory` (anything with `sample`, `duration`, `goal`) from rest, bypassing the planner."""
        core = self.core
        planned = Planned(core.decider.generation, core.commander.time, trajectory.goal, None, trajectory, None, 0.0)
        assert self.core_commands.usable(planned), "not enabled, or a command came since"
        return self.core_commands.install(planned, time.perf_counter())

    def _current_run(self) -> CommandRun | None:
        if self._timing_out is not None:
            return next((r for r in self.commands if r.generation == self._timing_out), None)
        task = asyncio.current_task(self.loop)
        return None if task is None else self._runs.get(task)

    def _on_event(self, event: Event) -> None:
        core = self.core
        commanded = core.commander.pose if core.commander.active else None
        commander = core.commander
        switch_in = 0.0 if commander.scheduled is None else max(0.0, commander.scheduled[1] - commander.time)
        self.events.append(EventRecord(self.tick, event, self._current_run(), core.decider.drives,
                                       self._drives_before, commanded, commander.delay, switch_in))

    def mode_reasons(self) -> list[str]:
        return [str(r.event.data["reason"]) for r in self.events if r.event.kind.value == "mode"]

    def faults(self) -> list[str]:
        return [str(r.event.data["code"]) for r in self.events if r.event.kind.value == "fault"]

    # ------------------------------------------------------------------ the end

    def close(self) -> None:
        """Cancel what is left on the loop (commands, the supervisor, the liveness timers), close it, un-patch."""
        try:
            pending = [t for t in asyncio.all_tasks(self.loop) if not t.done()]
            for task in pending:
                task.cancel()
            if pending:
                self.loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            for run in self.commands:  # retrieved, so that none is logged as "never retrieved"
                if run.task.done() and not run.task.cancelled():
                    run.task.exception()
            self.loop.close()
        finally:
            self._patches.close()
