"""The daemon's core: the mode machine and the control loop, one tick per STATE frame from the MCU.

The MCU's timer paces everything: each STATE it sends is answered at once with a SETPOINT (IK of the trajectory
sampled at the MCU's own timestamp), and then measured — calibration, forward kinematics, snapshot, listeners. No host
timer sits at the sampling point, so asyncio's ~1 ms timer granularity never shows in the loop.

All state is touched on one event loop: the caller's (`start()`), or with `start(own_thread=True)` a loop of the core's
own, on a thread of its own, so that the HTTP server's work and its share of the GIL do not sit between a STATE and
its SETPOINT (docs/performance.md, "Control loop", has the measurements). The public coroutines may be awaited from
any loop: they hop over with `run_coroutine_threadsafe` (a goal planned on the caller's thread, with a callback that
installs it). Listeners are then called on the core's thread.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import functools
import logging
import math
import operator
import os
import threading
import time
import uuid
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any, NamedTuple, TypeVar

import numpy as np

from kinematics import (
    ForwardKinematicsDiverged,
    Geometry,
    KinematicsError,
    Pose,
    UnreachablePose,
    forward,
    inverse,
)
from protocol import (
    PROTOCOL_VERSION,
    ClearFault,
    Config,
    Disable,
    Enable,
    FaultCode,
    Frame,
    Hello,
    HelloReply,
    Nak,
    NakReason,
    ProtocolError,
    Setpoint,
    State,
    check_hello_reply,
)
from service.calibration import Calibration
from service.link import Link, LinkError
from service.loopstats import LoopRecorder
from service.model import (
    ControllerError,
    Event,
    EventKind,
    FaultInfo,
    FaultLatched,
    FKInfo,
    GoalAccepted,
    GoalInfo,
    LinkStats,
    Mode,
    NotConnected,
    NotEnabled,
    PoseReading,
    StateSnapshot,
)
from service.reconnect import Backoff
from service.trajectory import (
    MotionLimits,
    Trajectory,
    TrajectoryError,
    Twist,
    compose_relative,
    plan,
    stop_trajectory,
)

__all__ = ["Controller", "ControllerSettings"]

log = logging.getLogger(__name__)

T = TypeVar("T")
_MCU_CLOCK_WRAP = 1 << 32  # STATE.mcu_time_us is a u32: it wraps every 71.6 minutes


@dataclass(frozen=True, slots=True)
class ControllerSettings:
    """What the controller needs from the configuration, in SI units."""

    robot: str = "default"
    rate_hz: int = 500
    watchdog_ms: int = 100
    tracking_error: float = math.radians(10.0)
    tracking_error_time: float = 0.25
    stale_periods: float = 3.0
    stale_min: float = 0.05
    handshake_timeout: float = 1.0
    reconnect_min: float = 0.2
    reconnect_max: float = 5.0
    baud: int = 1_000_000
    codec: str = "binary"


# A SETPOINT prepared for MCU time t serves a STATE stamped within this of t (an MCU clock a microsecond or two off
# its nominal period); sampling the path that far off moves the command by nanometres.
_SAME_TICK_S = 10e-6
_SWITCH_LEAD_FIRST_S = 0.02
_SWITCH_LEAD_MIN_PERIODS = 2
_SWITCH_LEAD_MAX_S = 0.25


@dataclass(slots=True)
class _Command:
    """One tick's SETPOINT and the command state it leads to, computed for MCU time `t` from `basis`."""

    t: float
    basis: tuple[object, ...]
    trajectory: Trajectory | None  # the trajectory in force at t (the pending one, if it takes over)
    traj_t0: float
    took_pending: bool
    done: bool
    pose: Pose | None
    twist: Twist
    joints: np.ndarray | None
    target: np.ndarray
    setpoint: Setpoint | None  # None when IK failed (`error`)
    error: KinematicsError | None
    encoded: tuple[int, bytes] | None = None  # the SETPOINT's frame, encoded ahead (`Link.encode_next`)

    def computed_from(self, basis: tuple[object, ...]) -> bool:
        # Identity, not equality: the basis holds numpy arrays. map() rather than a generator: this runs every tick.
        return len(self.basis) == len(basis) and all(map(operator.is_, self.basis, basis))


class _Basis(NamedTuple):
    """What a goal is planned from: the core's command state, as of one tick (or of now, on the core).

    A NamedTuple, not a frozen dataclass: the core builds one every tick, and a frozen dataclass's __init__ costs
    several times as much (py-spy of the core at 1 kHz: 5.8 % of its GIL time).
    """

    mode: Mode
    trajectory: Trajectory | None
    traj_t0: float
    pending: tuple[Trajectory, float] | None
    cmd_pose: Pose | None
    cmd_time: float
    goal: tuple[str, Pose] | None
    limits: MotionLimits  # replaced whole on a reload (SIGHUP): a plan under the old ones is not installed


@dataclass(frozen=True, slots=True)
class _Planned:
    """A goal planned from `basis`: its trajectory, or the refusal (raised only while the basis is current)."""

    basis: _Basis
    target: Pose
    switch_at: float | None  # MCU time the new trajectory takes over from the old one; None from rest
    trajectory: Trajectory | None
    error: TrajectoryError | None
    seconds: float


def _settle(target: concurrent.futures.Future[T], source: asyncio.Future[T]) -> None:
    """Give `target`, already running, the outcome of `source` (a task's done callback)."""
    if source.cancelled():
        target.set_exception(ControllerError("the control core stopped before the goal was installed"))
    elif (exc := source.exception()) is not None:
        target.set_exception(exc)
    else:
        target.set_result(source.result())


def pin_thread(cpu: int, what: str) -> bool:
    """Pin the calling thread (alone) to `cpu`; False, with a warning naming `what`, if this process may not."""
    try:
        os.sched_setaffinity(0, {cpu})  # 0: the calling thread, on Linux
    except (OSError, ValueError) as exc:
        log.warning("%s is not pinned: CPU %d refused (%s); this process may use CPUs %s", what, cpu, exc,
                    sorted(os.sched_getaffinity(0)))
        return False
    return True


def _like_the_process(cpus: frozenset[int]) -> None:
    """A worker thread's initializer: normal scheduling on `cpus`, whatever the core's thread that starts it has."""
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.sched_setaffinity(0, cpus)


class HandshakeError(ConnectionError):
    """The MCU did not answer HELLO/CONFIG as the protocol says."""


class Controller:
    """Owns the link to the MCU, the mode machine and the control loop. See docs/architecture.md."""

    def __init__(
        self,
        url: str,
        *,
        geometry: Geometry,
        calibration: Calibration,
        limits: MotionLimits,
        settings: ControllerSettings = ControllerSettings(),
    ) -> None:
        self.url = url
        self.robot = settings.robot
        self.geometry = geometry
        self.calibration = calibration
        self.limits = limits
        self.settings = settings
        self.period = 1.0 / settings.rate_hz
        # A host without real-time scheduling cannot promise 3 periods (6 ms at 500 Hz): GC pauses and GIL
        # hand-offs alone exceed that (docs/performance.md). The floor keeps a slow host from faulting a live MCU.
        self.stale_timeout = max(settings.stale_periods * self.period, settings.stale_min)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self._supervisor: asyncio.Task[None] | None = None
        self._closing = False
        self._link: Link | None = None
        self._lost: asyncio.Future[Exception | None] | None = None
        self._hello: asyncio.Future[HelloReply] | None = None
        self._first_state: asyncio.Future[State] | None = None
        self._enabled_ack: asyncio.Future[None] | None = None
        self._cleared_ack: asyncio.Future[None] | None = None
        self._stale_timer: asyncio.TimerHandle | None = None
        self._dead_timer: asyncio.TimerHandle | None = None
        self._reconnects = 0
        self._naks = 0
        self._connected_once = False
        self._last_tick = 0.0

        self._mode = Mode.DISCONNECTED
        self._fault: FaultInfo | None = None
        self._sequence = 0
        self._config_seq: int | None = None
        self._recorder = LoopRecorder(settings.rate_hz)
        self._mcu_raw: int | None = None
        self._mcu_clock = 0.0  # seconds, unwrapped
        self._mcu_step = self.period  # the MCU's last period, to predict the next STATE's time
        self._prepared: _Command | None = None  # the next tick's SETPOINT, worked out ahead

        self._measured: PoseReading | None = None
        self._measured_pose: Pose = geometry.home
        self._fk: FKInfo | None = None
        self._mcu_time_us: int | None = None

        # Commanded side; only meaningful while enabled.
        self._cmd_pose: Pose | None = None
        self._cmd_twist: Twist = Twist.zero()
        self._cmd_joints: np.ndarray | None = None
        self._cmd_angles: np.ndarray | None = None
        self._cmd_time = 0.0  # MCU clock of the last command tick
        self._trajectory: Trajectory | None = None
        self._traj_t0 = 0.0
        self._goal: tuple[str, Pose] | None = None
        self._pending: tuple[Trajectory, float] | None = None  # (trajectory, MCU time it takes over)
        # How far past the basis tick a replacement switches: at first 20 ms, then a period more than the oldest
        # of the last few plans at their install (MCU time from the tick planned from to the install), so that a
        # plan is installed before its switch (else it is planned again) without every replacement waiting 20 ms.
        self._switch_lead = _SWITCH_LEAD_FIRST_S
        self._plan_ages: collections.deque[float] = collections.deque(maxlen=8)
        # (trajectory, perf_counter of the request, planning seconds) until its first SETPOINT is written
        self._goal_timing: tuple[Trajectory, float, float] | None = None
        self.last_goal_latency: tuple[float, float] | None = None  # (request → first SETPOINT, planning), s
        self._goal_lock = asyncio.Lock()
        # Published by the core after every tick, for planning on the caller's thread (see `submit_goal`).
        self._basis: _Basis | None = None
        self._over_error_since: float | None = None

        self._state_listeners: list[Callable[[StateSnapshot], None]] = []
        self._event_listeners: list[Callable[[Event], None]] = []
        self._latency_observers: list[Callable[[float], None]] = []
        self._snapshot = self._build_snapshot()

    # ------------------------------------------------------------------ lifecycle

    async def start(
        self, *, own_thread: bool = False, fifo_priority: int | None = None, cpu: int | None = None
    ) -> None:
        """Start connecting (in the background). Never moves the robot: drives stay off until `enable()`.

        `own_thread`: run the link and the loop on a new thread with its own event loop instead of the caller's.
        `fifo_priority`: with `own_thread`, put that thread (alone) under SCHED_FIFO at this priority, so other
        processes do not preempt a tick; without the privilege (CAP_SYS_NICE) it logs a warning and runs as is.
        `cpu`: with `own_thread`, pin that thread (and the worker threads it starts) to this CPU; one this process
        may not use gets a warning, and the thread runs unpinned.
        """
        if not own_thread:
            self._loop = asyncio.get_running_loop()
            self._supervisor = asyncio.create_task(self._supervise(), name=f"hexapod-{self.robot}-link")
            return
        started = threading.Event()
        every_cpu = frozenset(os.sched_getaffinity(0))

        def run() -> None:
            if cpu is not None:
                pin_thread(cpu, "the control core")
            if fifo_priority is not None:
                try:
                    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))  # this thread only
                except OSError as exc:
                    log.warning("control core stays at normal priority: SCHED_FIFO %d refused: %s",
                                fifo_priority, exc)
            loop = asyncio.new_event_loop()
            asyncio.set_event_loop(loop)
            if fifo_priority is not None or cpu is not None:
                # Threads inherit their creator's policy and CPUs: without this, the executor that plans goals (and
                # opens serial ports) would run at real-time priority too, where a long plan could starve everything
                # else, and on the core's one CPU, where it would wait for the core and the main thread.
                loop.set_default_executor(
                    concurrent.futures.ThreadPoolExecutor(
                        max_workers=2, thread_name_prefix=f"hexapod-{self.robot}-worker",
                        initializer=functools.partial(_like_the_process, every_cpu),
                    )
                )
            self._loop = loop
            self._supervisor = loop.create_task(self._supervise(), name=f"hexapod-{self.robot}-link")
            started.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(loop.shutdown_default_executor())
                loop.close()

        self._thread = threading.Thread(target=run, name=f"hexapod-{self.robot}-core", daemon=True)
        self._thread.start()
        started.wait()

    async def close(self) -> None:
        """Drives off, link closed (and the core's thread stopped, if it has one). Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        await self._on_core(self._close)
        thread, loop = self._thread, self._loop
        if thread is not None and loop is not None:
            loop.call_soon_threadsafe(loop.stop)
            await asyncio.to_thread(thread.join, 5.0)

    async def _close(self) -> None:
        self._closing = True
        link = self._link
        if link is not None and link.is_open:
            await self._disable()
            # Let the DISABLE reach the wire before the fd goes away.
            await asyncio.sleep(0.02)
        if self._supervisor is not None:
            self._supervisor.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._supervisor
        self._drop_link()

    # ------------------------------------------------------------------ public API

    def snapshot(self) -> StateSnapshot:
        return self._snapshot

    async def read_snapshot(self) -> StateSnapshot:
        """`snapshot()` as the REST API's interface has it (async: there, it may be a call to this process)."""
        return self._snapshot

    @property
    def mode(self) -> Mode:
        return self._mode

    def is_healthy(self, max_age: float) -> bool:
        """True while the loop does its job: STATE frames handled within `max_age` s, or the link supervisor
        retrying (disconnected) or holding a fault. A control loop that stopped handling frames is not healthy."""
        if self._supervisor is None or self._supervisor.done():
            return False
        if self._mode in (Mode.DISCONNECTED, Mode.FAULT):
            return True
        return time.monotonic() - self._last_tick < max_age

    def add_listener(
        self,
        *,
        on_state: Callable[[StateSnapshot], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> Callable[[], None]:
        if on_state is not None:
            self._state_listeners.append(on_state)
        if on_event is not None:
            self._event_listeners.append(on_event)

        def remove() -> None:
            if on_state is not None and on_state in self._state_listeners:
                self._state_listeners.remove(on_state)
            if on_event is not None and on_event in self._event_listeners:
                self._event_listeners.remove(on_event)

        return remove

    def add_latency_observer(self, observer: Callable[[float], None]) -> None:
        """Called with every response latency (STATE received → SETPOINT written), in seconds."""
        self._latency_observers.append(observer)

    async def enable(self) -> None:
        await self._on_core(self._enable)

    async def disable(self) -> None:
        await self._on_core(self._disable)

    async def stop(self) -> None:
        await self._on_core(self._stop)

    async def reset(self) -> None:
        await self._on_core(self._reset)

    async def submit_goal(
        self, pose: Pose, *, duration: float | None = None, relative: bool = False
    ) -> GoalAccepted:
        requested = time.perf_counter()
        planned = None
        basis = self._basis
        if self._thread is not None and self._loop is not asyncio.get_running_loop() and basis is not None:
            # The core has a thread of its own, and this is another one: plan right here, from the state the core
            # published at its last tick, and hand the core only the result to install. A plan on the core's
            # behalf would cost two more hand-overs between threads on the way to the first SETPOINT (measured:
            # docs/performance.md); the core checks that its state is still the one planned from.
            planned = self._plan_goal(basis, pose, duration, relative)
        if planned is not None:
            return await self._hand_over(planned, pose, duration, relative, requested)

        async def go() -> GoalAccepted:
            return await self._submit_goal(pose, duration, relative, requested, None)

        return await self._on_core(go)

    async def _hand_over(
        self, planned: _Planned, pose: Pose, duration: float | None, relative: bool, requested: float
    ) -> GoalAccepted:
        """Have the core install `planned` in a callback, or else plan `pose` again the long way. Not a coroutine
        on the core's loop: its task would start a turn of that loop later, often after a whole tick (measured:
        0.13 ms more to the first SETPOINT)."""
        loop = self._loop
        assert loop is not None
        self._check_core_alive()
        result: concurrent.futures.Future[GoalAccepted] = concurrent.futures.Future()

        def install() -> None:
            if not result.set_running_or_notify_cancel():
                return
            try:
                accepted = self._install_now(planned, requested)
            except BaseException as exc:
                result.set_exception(exc)
                return
            if accepted is not None:
                result.set_result(accepted)
                return
            task = loop.create_task(self._submit_goal(pose, duration, relative, requested, planned))
            task.add_done_callback(functools.partial(_settle, result))

        loop.call_soon_threadsafe(install)
        return await asyncio.wrap_future(result)

    async def run_on_core(self, fn: Callable[[], None]) -> None:
        """Call ``fn`` on the control core's event loop (its thread, with `own_thread`), and return after it has run."""

        async def call() -> None:
            fn()

        await self._on_core(call)

    async def _on_core(self, fn: Callable[[], Coroutine[Any, Any, T]]) -> T:
        loop = self._loop
        if loop is None or loop is asyncio.get_running_loop():
            return await fn()
        self._check_core_alive()
        return await asyncio.wrap_future(asyncio.run_coroutine_threadsafe(fn(), loop))

    def _check_core_alive(self) -> None:
        if self._thread is not None and not self._thread.is_alive():
            raise ControllerError("the control core's thread has stopped")

    # ------------------------------------------------------------------ commands (on the core's loop)

    def _require_connected(self) -> Link:
        if self._mode is Mode.DISCONNECTED or self._link is None or not self._link.is_open:
            raise NotConnected(f"not connected to the MCU at {self.url}")
        return self._link

    async def _enable(self) -> None:
        link = self._require_connected()
        if self._mode is Mode.FAULT:
            raise FaultLatched(self._fault_text())
        if self._mode in (Mode.ENABLED, Mode.MOVING):
            return
        measured = self._measured
        if measured is None:
            raise NotConnected("no measurement from the MCU yet")
        angles = np.array(measured.drive_angles)
        try:
            joints = inverse(self.geometry, measured.pose).joints
        except UnreachablePose as exc:
            raise ControllerError(f"cannot enable at the measured pose: {exc}") from exc
        lo, hi = self.geometry.drive_limits
        if np.any(angles < lo) or np.any(angles > hi):
            bad = [i for i, a in enumerate(angles) if not lo <= a <= hi]
            raise ControllerError(
                f"cannot enable: drive(s) {bad} outside the drive limits "
                f"[{math.degrees(lo):.1f}°, {math.degrees(hi):.1f}°]; move the platform back by hand"
            )
        # Commanded starts exactly where the robot is, so nothing jumps.
        self._cmd_pose = measured.pose
        self._cmd_twist = Twist.zero()
        self._cmd_joints = joints
        self._cmd_angles = angles
        self._trajectory = None
        self._pending = None
        self._goal = None
        self._over_error_since = None
        assert self._loop is not None
        self._enabled_ack = self._loop.create_future()
        link.send(Enable())
        self._set_mode(Mode.ENABLED, "enabled by request")
        try:
            await asyncio.wait_for(asyncio.shield(self._enabled_ack), self.settings.handshake_timeout)
        except TimeoutError as exc:
            self._disable_drives()
            if self._mode is not Mode.FAULT:
                self._set_mode(Mode.DISABLED, "MCU did not confirm ENABLE")
            raise ControllerError("the MCU did not confirm ENABLE in time") from exc
        finally:
            self._enabled_ack = None

    async def _disable(self) -> None:
        self._disable_drives()
        if self._mode in (Mode.ENABLED, Mode.MOVING):
            self._finish_goal("disabled")
            self._set_mode(Mode.DISABLED, "disabled by request")

    async def _stop(self) -> None:
        if self._mode not in (Mode.ENABLED, Mode.MOVING):
            raise self._not_enabled_error()
        if self._mode is Mode.MOVING and self._cmd_pose is not None:
            self._pending = None
            self._trajectory = stop_trajectory(self._cmd_pose, self._cmd_twist, self.limits)
            self._traj_t0 = self._cmd_time
            self._finish_goal("stopped")

    async def _reset(self) -> None:
        if self._mode is not Mode.FAULT:
            return
        link = self._link
        if link is None or not link.is_open:
            self._fault = None
            self._set_mode(Mode.DISCONNECTED, "fault cleared; link down")
            return
        assert self._loop is not None
        self._cleared_ack = self._loop.create_future()
        link.send(Disable())
        link.send(ClearFault())
        try:
            # STATE frames already on their way still carry the old fault bits: wait for one that does not.
            await asyncio.wait_for(asyncio.shield(self._cleared_ack), self.settings.handshake_timeout)
        except TimeoutError as exc:
            raise ControllerError("the MCU did not clear its fault; is the cause still there?") from exc
        finally:
            self._cleared_ack = None
        self._fault = None
        self._set_mode(Mode.DISABLED, "fault cleared by request")

    def _basis_now(self) -> _Basis:
        return _Basis(self._mode, self._trajectory, self._traj_t0, self._pending, self._cmd_pose, self._cmd_time,
                      self._goal, self.limits)

    def _still(self, basis: _Basis) -> bool:
        """Whether the command state is still what `basis` saw (on the core's loop): a plan from it may be used."""
        return (self._trajectory is basis.trajectory and self._traj_t0 == basis.traj_t0
                and self._pending is basis.pending and self._goal is basis.goal and self.limits is basis.limits
                and (basis.trajectory is not None or self._cmd_pose is basis.cmd_pose))

    def _plan_goal(self, basis: _Basis, pose: Pose, duration: float | None, relative: bool) -> _Planned | None:
        """Plan `pose` from `basis`, on any thread: of the core's changing state it reads only `basis` and the
        switch's lead (a float). None when the basis is not enabled."""
        if basis.mode not in (Mode.ENABLED, Mode.MOVING) or basis.cmd_pose is None:
            return None
        old = basis.trajectory
        started = time.perf_counter()
        if old is None:
            switch_at, start_pose, start_twist = None, basis.cmd_pose, Twist.zero()
        else:
            switch_at = basis.cmd_time + self._switch_lead
            sample = old.sample(switch_at - basis.traj_t0)
            start_pose, start_twist = sample.pose, sample.twist
        base = basis.goal[1] if basis.goal else basis.cmd_pose
        target, trajectory, error = base, None, None
        try:
            target = compose_relative(base, pose.xyzrpy()) if relative else pose
            trajectory = plan(self.geometry, start_pose, target, basis.limits, start_twist=start_twist,
                              duration=duration)
        except TrajectoryError as exc:
            error = exc
        return _Planned(basis, target, switch_at, trajectory, error, time.perf_counter() - started)

    def _usable(self, planned: _Planned) -> bool:
        """Whether `planned` may be installed now: made from the current command state, its switch still ahead.
        Records its age either way (for the lead of the next switch)."""
        self._plan_ages.append(self._cmd_time - planned.basis.cmd_time)
        late = planned.switch_at is not None and self._cmd_time >= planned.switch_at
        lead = max(max(self._plan_ages) + self.period, _SWITCH_LEAD_MIN_PERIODS * self.period)
        if late:
            lead = max(lead, 2.0 * self._switch_lead)  # it will be planned again: give that plan more time
        self._switch_lead = min(lead, _SWITCH_LEAD_MAX_S)  # bounded, should the MCU's clock ever jump
        return self._still(planned.basis) and not late

    async def _submit_goal(
        self, pose: Pose, duration: float | None, relative: bool, requested: float, planned: _Planned | None
    ) -> GoalAccepted:
        # Checking a whole path takes a millisecond or more: longer than a tick, and it must not hold up the
        # SETPOINTs (the MCU's watchdog is waiting). So the plan is made on another thread (the caller's, see
        # `submit_goal`, or else a worker's), starting from where the current trajectory *will be* at a switch
        # time a little ahead; the old trajectory runs on until then, and the new one takes over at exactly that
        # pose and velocity.
        async with self._goal_lock:
            for _attempt in range(5):
                if self._mode not in (Mode.ENABLED, Mode.MOVING) or self._cmd_pose is None:
                    raise self._not_enabled_error()
                if planned is None or not self._still(planned.basis):
                    assert self._loop is not None
                    planned = await self._loop.run_in_executor(
                        None, self._plan_goal, self._basis_now(), pose, duration, relative)
                    if planned is None or self._mode not in (Mode.ENABLED, Mode.MOVING):
                        raise self._not_enabled_error()
                if self._usable(planned):
                    return self._install(planned, requested)
                planned = None  # the world moved on while we planned (a stop, or planning overran): plan again
            raise ControllerError("could not plan the goal in time (the control loop kept moving); try again")

    def _install_now(self, planned: _Planned, requested: float) -> GoalAccepted | None:
        """Install a plan made on another thread, in one callback on the core's loop; None if it cannot be (a goal
        is being planned on the core's behalf, the drives are off, or the plan is stale), and the goal must go
        the long way, `_submit_goal`."""
        if self._goal_lock.locked() or self._mode not in (Mode.ENABLED, Mode.MOVING) or self._cmd_pose is None:
            return None
        return self._install(planned, requested) if self._usable(planned) else None

    def _install(self, planned: _Planned, requested: float) -> GoalAccepted:
        """Make a usable plan the current goal, or raise the refusal it is (computed from the current state)."""
        if planned.error is not None:
            raise planned.error
        trajectory, target, switch_at = planned.trajectory, planned.target, planned.switch_at
        assert trajectory is not None
        goal_id = uuid.uuid4().hex[:12]
        if self._goal is not None:
            self._emit(EventKind.GOAL_REPLACED, id=self._goal[0], by=goal_id)
        first, sent = None, None
        if switch_at is None:
            # From rest the path starts a tick back, so that its first step answers the STATE already answered:
            # written now, it supersedes the hold at the MCU's next tick (the MCU applies the newest SETPOINT
            # received since its last tick), a tick earlier than the next STATE's answer would. The wire first:
            # the events and the mode change below take a few hundred microseconds.
            self._trajectory, self._traj_t0 = trajectory, self._mcu_clock - self._mcu_step
            first = self._tick_command()
            sent = None if first is None else self._write(first)
        else:
            self._pending = (trajectory, switch_at)
        self._goal = (goal_id, target)
        self._goal_timing = (trajectory, requested, planned.seconds)
        self._emit(EventKind.GOAL_ACCEPTED, id=goal_id, pose=target, duration=trajectory.duration)
        self._set_mode(Mode.MOVING, f"goal {goal_id}")
        if first is not None:
            self._advance(first, sent)
        self._prepare_next()  # so that the next STATE is answered on the new path with a write alone
        return GoalAccepted(goal_id, trajectory.duration)

    def _not_enabled_error(self) -> ControllerError:
        if self._mode is Mode.FAULT:
            return FaultLatched(self._fault_text())
        if self._mode is Mode.DISCONNECTED:
            return NotConnected(f"not connected to the MCU at {self.url}")
        return NotEnabled(f"drives are not enabled (mode {self._mode.value}); POST /v1/enable first")

    def _fault_text(self) -> str:
        f = self._fault
        return f"fault latched: {f.code}: {f.message}; POST /v1/reset clears it" if f else "fault latched"

    # ------------------------------------------------------------------ connection supervision

    async def _supervise(self) -> None:
        backoff = Backoff(self.settings.reconnect_min, self.settings.reconnect_max)
        while not self._closing:
            try:
                await self._connect_once(backoff)
            except asyncio.CancelledError:
                raise
            except (LinkError, HandshakeError, ProtocolError, OSError) as exc:
                log.warning("link %s: %s", self.url, exc)
            except Exception:
                log.exception("link %s: unexpected error", self.url)
            self._drop_link()
            if self._closing:
                break
            if self._mode is not Mode.DISCONNECTED:
                self._set_mode(Mode.DISCONNECTED, "link lost")
            await asyncio.sleep(backoff.next_delay())

    async def _connect_once(self, backoff: Backoff) -> None:
        loop = asyncio.get_running_loop()
        self._lost = loop.create_future()
        self._hello = loop.create_future()
        self._first_state = loop.create_future()
        lost = self._lost
        link = Link(
            self.url,
            baud=self.settings.baud,
            codec_name=self.settings.codec,
            on_frame=self._on_frame,
            on_lost=self._on_lost,
        )
        await link.open()
        self._link = link
        timeout = self.settings.handshake_timeout
        link.send(Hello(*PROTOCOL_VERSION))
        reply = await self._await_or_lost(self._hello, timeout, "HELLO reply")
        check_hello_reply(reply)
        if reply.channels != 6:
            raise HandshakeError(f"MCU reports {reply.channels} channels; this robot needs 6")
        self._mcu_raw = None
        self._recorder.reset_link()
        self._config_seq = link.send(Config(rate_hz=self.settings.rate_hz, watchdog_ms=self.settings.watchdog_ms))
        # Whatever the MCU was doing before we came, the drives are off until someone enables them.
        link.send(Disable())
        first = await self._await_or_lost(self._first_state, timeout, "first STATE")
        if first.watchdog_tripped and first.fault in (FaultCode.WATCHDOG, FaultCode.NONE):
            # Latched by our own absence while the link was down: that loss is already reported as such.
            log.warning("clearing the watchdog fault the MCU latched while the link was down")
            link.send(ClearFault())
        self._last_tick = time.monotonic()
        backoff.reset()
        if self._connected_once:
            self._reconnects += 1
        self._connected_once = True
        self._fault = None if self._mode is not Mode.FAULT else self._fault
        self._set_mode(Mode.DISABLED, f"connected to {self.url} (firmware {'.'.join(map(str, reply.firmware))})")
        self._arm_stale_timer()
        exc = await lost
        if exc is not None:
            raise LinkError(f"{self.url}: {exc}")
        raise LinkError(f"{self.url}: link closed")

    async def _await_or_lost(self, fut: asyncio.Future[T], timeout: float, what: str) -> T:
        assert self._lost is not None
        done, _ = await asyncio.wait({fut, self._lost}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
        if fut in done:
            return fut.result()
        if self._lost in done:
            raise LinkError(f"{self.url}: link closed while waiting for {what}")
        raise HandshakeError(f"{self.url}: no {what} within {timeout:.1f} s")

    def _on_lost(self, exc: Exception | None) -> None:
        if self._lost is not None and not self._lost.done():
            self._lost.set_result(exc)

    def _drop_link(self) -> None:
        for timer in (self._stale_timer, self._dead_timer):
            if timer is not None:
                timer.cancel()
        self._stale_timer = self._dead_timer = None
        if self._link is not None:
            self._link.close()
        self._link = None
        for fut in (self._hello, self._first_state):
            if fut is not None and not fut.done():
                fut.cancel()
        self._measured = None
        self._cmd_pose = None
        self._trajectory = None
        self._pending = None
        if self._goal is not None:
            self._finish_goal("link lost")
        self._refresh_snapshot()

    def _arm_stale_timer(self) -> None:
        # One lazy timer, not one per tick: when it fires it looks at the time of the last STATE and re-arms itself
        # for the remainder, so the hot path only stores a timestamp.
        assert self._loop is not None
        if self._stale_timer is None:
            self._stale_timer = self._loop.call_later(self.stale_timeout, self._on_stale)

    def _on_stale(self) -> None:
        assert self._loop is not None
        self._stale_timer = None
        if self._link is None:
            return
        limit = self.stale_timeout
        silent = time.monotonic() - self._last_tick
        if silent < limit:
            self._stale_timer = self._loop.call_later(limit - silent, self._on_stale)
            return
        # Frames that arrived while the loop was busy may be waiting in the same iteration as this timer: give the
        # reader two iterations to drain them before calling the MCU stale.
        self._loop.call_soon(self._loop.call_soon, self._confirm_stale)

    def _confirm_stale(self) -> None:
        assert self._loop is not None
        if self._link is None:
            return
        limit = self.stale_timeout
        silent = time.monotonic() - self._last_tick
        if silent < limit:
            self._arm_stale_timer()
            return
        if self._mode in (Mode.ENABLED, Mode.MOVING, Mode.DISABLED):
            self._enter_fault(
                "stale_mcu",
                f"no STATE from the MCU for {silent * 1000:.1f} ms "
                f"(limit {limit * 1000:.1f} ms)",
            )
        # Silent for longer than a handshake may take: the MCU is gone or was reset; start over.
        if self._dead_timer is None:
            self._dead_timer = self._loop.call_later(self.settings.handshake_timeout, self._on_dead)

    def _on_dead(self) -> None:
        self._dead_timer = None
        log.warning("MCU silent for %.1f s: reconnecting", self.settings.handshake_timeout)
        self._on_lost(LinkError("MCU stopped sending STATE"))

    # ------------------------------------------------------------------ frames

    def _on_frame(self, frame: Frame, t_rx: float) -> None:
        msg = frame.message
        if type(msg) is State:
            self._on_state(msg, t_rx)
        elif type(msg) is HelloReply:
            if self._hello is not None and not self._hello.done():
                self._hello.set_result(msg)
        elif type(msg) is Nak:
            self._on_nak(msg)
        else:
            log.warning("unexpected %s from the MCU", type(msg).__name__)

    def _on_nak(self, nak: Nak) -> None:
        self._naks += 1
        if nak.reason is NakReason.HELLO_REQUIRED:
            if self._hello is not None and self._hello.done():
                # The MCU forgot the handshake: it was reset. Everything it had is gone; start over.
                self._enter_fault("mcu_reset", "the MCU was reset (it asks for HELLO again)")
                self._on_lost(LinkError("MCU reset"))
            return
        if nak.reason is NakReason.VERSION_MISMATCH and self._hello is not None and not self._hello.done():
            self._hello.set_exception(
                HandshakeError(f"MCU refused protocol version {PROTOCOL_VERSION[0]}.{PROTOCOL_VERSION[1]}")
            )
            return
        if (nak.refused_type == Config.TYPE and nak.refused_seq == self._config_seq
                and self._first_state is not None and not self._first_state.done()):
            # Without CONFIG the MCU never starts its timer: say why instead of timing out on the first STATE.
            self._first_state.set_exception(HandshakeError(
                f"MCU refused CONFIG (rate {self.settings.rate_hz} Hz, watchdog {self.settings.watchdog_ms} ms): "
                f"{nak.reason.name}"))
            return
        if nak.reason is NakReason.FAULT_LATCHED and self._enabled_ack is not None and not self._enabled_ack.done():
            self._enabled_ack.set_exception(FaultLatched("the MCU has a fault latched; POST /v1/reset"))
            self._set_mode(Mode.DISABLED, "the MCU refused ENABLE: fault latched")
            return
        if nak.reason is NakReason.NOT_ENABLED and self._mode not in (Mode.ENABLED, Mode.MOVING):
            return  # a SETPOINT that crossed a DISABLE on the wire
        log.warning("MCU refused type 0x%02x seq %d: %s", nak.refused_type, nak.refused_seq, nak.reason.name)

    def _on_state(self, state: State, t_rx: float) -> None:
        # Compute is timed from here, not from t_rx: frames that arrived together share one t_rx, and the time a
        # frame waited behind the others is response latency, not its own compute.
        started = time.perf_counter()
        self._last_tick = time.monotonic()
        if self._stale_timer is None:
            # Frames flow again after a silence (the timer only stops while stale).
            if self._dead_timer is not None:
                self._dead_timer.cancel()
                self._dead_timer = None
            self._arm_stale_timer()
        raw = state.mcu_time_us
        if self._mcu_raw is not None:
            step = ((raw - self._mcu_raw) % _MCU_CLOCK_WRAP) * 1e-6
            self._mcu_clock += step
            if 0 < step < 2 * self.period:
                self._mcu_step = step
        self._mcu_raw = raw
        self._mcu_time_us = raw
        if self._first_state is not None and not self._first_state.done():
            self._first_state.set_result(state)

        # Answer first: the SETPOINT is what the MCU is waiting for; measurement can follow.
        if self._mode in (Mode.ENABLED, Mode.MOVING):
            if self._enabled_ack is not None and not self._enabled_ack.done() and state.enabled:
                self._enabled_ack.set_result(None)
            sent = self._command_tick()
            if sent is not None:
                latency = sent - t_rx
                self._recorder.response(latency)
                for observe in self._latency_observers:
                    observe(latency)

        self._recorder.tick(t_rx, self._mcu_clock)  # after the answer: it only needs t_rx, taken on arrival
        self._measure(state)
        self._check_mcu(state)
        self._sequence += 1
        self._refresh_snapshot()
        self._prepare_next()
        self._basis = self._basis_now()
        self._recorder.computed(time.perf_counter() - started)

    def _prepare_next(self) -> None:
        """Work out the next tick's SETPOINT now, while the MCU is between ticks, so that the next STATE is answered
        with a write alone (the trajectory sample and IK are most of a tick's response time otherwise)."""
        link = self._link
        if self._mode in (Mode.ENABLED, Mode.MOVING) and self._cmd_angles is not None and link is not None:
            self._prepared = prepared = self._compute_command(self._mcu_clock + self._mcu_step)
            if prepared.setpoint is not None:
                prepared.encoded = link.encode_next(prepared.setpoint)

    def _command_basis(self) -> tuple[object, ...]:
        """What a tick's SETPOINT is computed from, besides the MCU time: if any of it changed (a goal, a stop,
        enable, new limits), a SETPOINT prepared ahead is stale."""
        return (self._trajectory, self._traj_t0, self._pending, self._cmd_angles, self._cmd_joints, self.limits)

    def _compute_command(self, t: float) -> _Command:
        """The SETPOINT for MCU time `t` from the current command state, without changing that state."""
        assert self._cmd_angles is not None
        basis = self._command_basis()
        trajectory, t0, took_pending = self._trajectory, self._traj_t0, False
        if self._pending is not None and t >= self._pending[1]:
            (trajectory, t0), took_pending = self._pending, True
        pose, twist, joints, done = self._cmd_pose, self._cmd_twist, self._cmd_joints, False
        target: np.ndarray = self._cmd_angles
        if trajectory is not None:
            sample = trajectory.sample(t - t0)
            pose, twist = sample.pose, sample.twist
            done = sample.done and (took_pending or self._pending is None)
            try:
                ik = inverse(self.geometry, pose, seed=self._cmd_joints)
            except KinematicsError as exc:
                return _Command(t, basis, trajectory, t0, took_pending, done, pose, twist, joints, target, None, exc)
            target, joints = ik.drive_angles, ik.joints
        # Safety net under the path check: never command past the drive limits or faster than the drive limit.
        step = self.limits.drive_speed * self.period * 1.05
        lo, hi = self.geometry.drive_limits
        # np.clip, spelled as its ufuncs: its Python wrapper cost ~7 µs a call, twice a tick.
        target = np.minimum(np.maximum(target, self._cmd_angles - step), self._cmd_angles + step)
        target = np.minimum(np.maximum(target, lo), hi)
        setpoint = Setpoint(tuple(target.tolist()))  # type: ignore[arg-type]
        return _Command(t, basis, trajectory, t0, took_pending, done, pose, twist, joints, target, setpoint, None)

    def _command_tick(self) -> float | None:
        """Send the SETPOINT for the latest STATE's tick and move the command state on to it; returns the
        `perf_counter()` just after it was written, None if none was."""
        cmd = self._tick_command()
        return None if cmd is None else self._advance(cmd, self._write(cmd))

    def _tick_command(self) -> _Command | None:
        """The command for the latest STATE's tick: the one prepared for it if still valid, else computed now."""
        if self._link is None or self._cmd_angles is None or self._cmd_joints is None:
            return None
        t = self._mcu_clock
        cmd, self._prepared = self._prepared, None
        if cmd is None or abs(cmd.t - t) > _SAME_TICK_S or not cmd.computed_from(self._command_basis()):
            cmd = self._compute_command(t)
        return cmd

    def _write(self, cmd: _Command) -> float | None:
        """Write `cmd`'s SETPOINT, if it has one; returns the `perf_counter()` just after."""
        link = self._link
        if cmd.setpoint is None or link is None:
            return None
        if cmd.encoded is not None:
            link.send_encoded(cmd.encoded, cmd.setpoint)
        else:
            link.send(cmd.setpoint)
        return time.perf_counter()

    def _advance(self, cmd: _Command, sent: float | None) -> float | None:
        """The bookkeeping after `cmd` was written (the wire first: this can wait a few microseconds); returns
        `sent`, or None if the command failed and the controller faulted."""
        trajectory = cmd.trajectory
        if cmd.took_pending:
            self._trajectory, self._traj_t0 = cmd.trajectory, cmd.traj_t0
            self._pending = None
        if trajectory is not None:
            self._cmd_twist = cmd.twist
            if cmd.done:
                self._trajectory = None
                self._cmd_twist = Twist.zero()
                if self._goal is not None:
                    self._finish_goal("arrived")
                if self._mode is Mode.MOVING:
                    self._set_mode(Mode.ENABLED, "goal reached")
            if cmd.error is not None:
                # The whole path was checked before it was accepted; reaching here means it was not enough.
                self._enter_fault("ik_failed", f"commanded pose became unreachable: {cmd.error}")
                return None
            self._cmd_joints = cmd.joints
            self._cmd_pose = cmd.pose
        self._cmd_angles = cmd.target
        self._cmd_time = cmd.t
        timing = self._goal_timing
        if timing is not None and sent is not None and trajectory is timing[0]:
            self._goal_timing = None
            self.last_goal_latency = (sent - timing[1], timing[2])
            # The benchmark reads this line: goal latency is request → first SETPOINT of the new path; for a goal
            # that replaced a moving one, that SETPOINT comes at the switch planned ahead.
            log.info("goal: first SETPOINT %.2f ms after the request (planning %.2f ms%s)",
                     self.last_goal_latency[0] * 1e3, timing[2] * 1e3,
                     ", replacing a moving goal" if cmd.took_pending else "")
        return sent

    def _measure(self, state: State) -> None:
        angles = self.calibration.angles_from_counts(state.adc)
        try:
            fk = forward(self.geometry, angles, seed=self._measured_pose)
        except ForwardKinematicsDiverged:
            try:
                fk = forward(self.geometry, angles, seed=self.geometry.home)
            except ForwardKinematicsDiverged as exc:
                log.warning("forward kinematics failed for the measured drive angles: %s", exc)
                self._measured = None
                self._fk = None
                return
        self._measured_pose = fk.pose
        self._measured = PoseReading(fk.pose, tuple(angles.tolist()))
        self._fk = FKInfo(fk.iterations, fk.residual)

    def _check_mcu(self, state: State) -> None:
        if self._mode is Mode.FAULT:
            clean = not state.watchdog_tripped and state.fault is FaultCode.NONE
            if clean and self._cleared_ack is not None and not self._cleared_ack.done():
                self._cleared_ack.set_result(None)
            return
        if state.watchdog_tripped or state.fault is not FaultCode.NONE:
            code = "mcu_watchdog" if state.watchdog_tripped else f"mcu_{state.fault.name.lower()}"
            self._enter_fault(code, f"the MCU reports {state.fault.name} (watchdog tripped: {state.watchdog_tripped})")
            return
        if self._mode in (Mode.ENABLED, Mode.MOVING) and self._enabled_ack is None and not state.enabled:
            self._enter_fault("mcu_disabled", "the MCU turned the drives off by itself")
            return
        error = self._tracking_error()
        if error is None or self._mode not in (Mode.ENABLED, Mode.MOVING):
            self._over_error_since = None
            return
        if error > self.settings.tracking_error:
            if self._over_error_since is None:
                self._over_error_since = self._mcu_clock
            elif self._mcu_clock - self._over_error_since >= self.settings.tracking_error_time:
                self._enter_fault(
                    "tracking_error",
                    f"drive tracking error {math.degrees(error):.1f}° above "
                    f"{math.degrees(self.settings.tracking_error):.1f}° for "
                    f"{self.settings.tracking_error_time:.2f} s",
                )
        else:
            self._over_error_since = None

    def _tracking_error(self) -> float | None:
        if self._cmd_angles is None or self._measured is None or self._mode not in (Mode.ENABLED, Mode.MOVING):
            return None
        # Scalar: for six numbers numpy's per-call overhead was ~12 µs of every tick.
        return max(abs(c - m) for c, m in zip(self._cmd_angles.tolist(), self._measured.drive_angles, strict=True))

    # ------------------------------------------------------------------ mode machine

    def _disable_drives(self) -> None:
        link = self._link
        if link is not None and link.is_open:
            with contextlib.suppress(LinkError):
                link.send(Disable())
        self._trajectory = None
        self._pending = None

    def _enter_fault(self, code: str, message: str) -> None:
        if self._mode is Mode.FAULT:
            return
        log.error("fault %s: %s", code, message)
        self._disable_drives()
        self._finish_goal("fault")
        self._fault = FaultInfo(code, message, time.time())
        if self._enabled_ack is not None and not self._enabled_ack.done():
            self._enabled_ack.set_exception(FaultLatched(f"fault {code}: {message}"))
        self._set_mode(Mode.FAULT, message)
        self._emit(EventKind.FAULT, code=code, message=message)

    def _finish_goal(self, how: str) -> None:
        if self._goal is not None:
            goal_id, _ = self._goal
            self._goal = None
            self._emit(EventKind.GOAL_FINISHED, id=goal_id, result=how)

    def _set_mode(self, mode: Mode, reason: str) -> None:
        if mode is self._mode:
            return
        previous = self._mode
        self._mode = mode
        if mode in (Mode.DISABLED, Mode.DISCONNECTED, Mode.FAULT):
            self._cmd_pose = None if mode is not Mode.FAULT else self._cmd_pose
            self._trajectory = None
            self._pending = None
        log.info("mode %s -> %s (%s)", previous.value, mode.value, reason)
        self._emit(EventKind.MODE, mode=mode.value, previous=previous.value, reason=reason)
        self._refresh_snapshot()

    def _emit(self, kind: EventKind, **data: Any) -> None:
        event = Event(kind, time.time(), data)
        for listener in list(self._event_listeners):
            try:
                listener(event)
            except Exception:
                log.exception("event listener failed; dropping it")
                self._event_listeners.remove(listener)

    # ------------------------------------------------------------------ snapshots

    def _build_snapshot(self) -> StateSnapshot:
        link = self._link
        link_stats = LinkStats(connected=False, port=self.url, reconnects=self._reconnects, naks=self._naks)
        if link is not None:
            st = link.decoder.stats
            link_stats = LinkStats(
                connected=link.is_open and self._mode is not Mode.DISCONNECTED,
                port=self.url,
                frames_rx=st.frames,
                frames_tx=link.counters.frames_tx,
                crc_errors=st.crc_errors,
                framing_errors=st.framing_errors,
                dropped_bytes=st.dropped_bytes,
                naks=self._naks,
                reconnects=self._reconnects,
            )
        commanded = None
        goal = None
        enabled = self._mode in (Mode.ENABLED, Mode.MOVING)
        if enabled and self._cmd_pose is not None and self._cmd_angles is not None:
            commanded = PoseReading(self._cmd_pose, tuple(self._cmd_angles.tolist()))
        if self._goal is not None and self._trajectory is not None:
            duration = self._trajectory.duration
            progress = 1.0 if duration <= 0 else min(1.0, max(0.0, (self._cmd_time - self._traj_t0) / duration))
            goal = GoalInfo(self._goal[0], self._goal[1], duration, progress)
        return StateSnapshot(
            robot=self.robot,
            stamp=time.time(),
            sequence=self._sequence,
            mode=self._mode,
            link=link_stats,
            loop=self._recorder.stats(time.monotonic()),
            mcu_time_us=self._mcu_time_us,
            measured=self._measured,
            fk=self._fk,
            commanded=commanded,
            goal=goal,
            tracking_error=self._tracking_error(),
            fault=self._fault,
        )

    def _refresh_snapshot(self) -> None:
        self._snapshot = snap = self._build_snapshot()
        for listener in list(self._state_listeners):
            try:
                listener(snap)
            except Exception:
                log.exception("state listener failed; dropping it")
                self._state_listeners.remove(listener)

