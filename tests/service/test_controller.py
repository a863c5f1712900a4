"""The controller against the simulated STM32 over a real pty (and TCP): modes, goals, faults, reconnects."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import os
import threading
import time
from collections.abc import AsyncIterator, Callable

import numpy as np
import pytest

from kinematics import Geometry, Pose, inverse
from service.calibration import Calibration
from service.controller import Controller, ControllerSettings
from service.core.commander import Advance, Command
from service.core.planning import plan_goal
from service.model import ControllerError, Event, EventKind, FaultLatched, Mode, NotConnected, NotEnabled, StateSnapshot
from service.sim import PtySimulator, TcpSimulator
from service.trajectory import MotionLimits, PathRefused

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


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position error in mm, largest angle error in degrees)."""
    d = a.xyzrpy() - b.xyzrpy()
    return float(np.linalg.norm(d[:3]) * 1000), float(np.degrees(np.max(np.abs(d[3:]))))


async def test_start_connects_disabled_and_never_moves(sim: PtySimulator, controller: Controller) -> None:
    before = sim.true_angles()
    await asyncio.sleep(0.3)
    snap = controller.snapshot()
    assert snap.mode is Mode.DISABLED
    assert snap.link.connected and snap.measured is not None and snap.commanded is None
    assert not sim.mcu.enabled
    assert np.allclose(sim.true_angles(), before, atol=1e-9)
    # FK of the resting robot is the home pose (cranks level), within the pots' quantisation.
    mm, deg = pose_error(snap.measured.pose, GEOMETRY.home)
    assert mm < 0.5 and deg < 0.2


async def test_enable_starts_from_measured_pose(controller: Controller) -> None:
    await controller.enable()
    await asyncio.sleep(0.05)
    snap = controller.snapshot()
    assert snap.mode is Mode.ENABLED
    assert snap.commanded is not None and snap.measured is not None
    # Commanded drive angles start exactly at what was measured at enable: nothing jumps.
    assert max(abs(c - m) for c, m in zip(snap.commanded.drive_angles, snap.measured.drive_angles, strict=True)) < (
        math.radians(0.3)
    )


async def test_goal_arrives_within_tolerance(sim: PtySimulator, controller: Controller) -> None:
    rec = Recorder(controller)
    await controller.enable()
    goal = Pose.from_xyzrpy(0.008, -0.005, 0.150, math.radians(3), math.radians(-2), math.radians(4))
    accepted = await controller.submit_goal(goal)
    assert accepted.duration > 0
    assert controller.mode is Mode.MOVING
    await wait_until(lambda: controller.mode is Mode.ENABLED, what="goal reached")
    await asyncio.sleep(0.3)  # let the servos settle after the last setpoint
    snap = controller.snapshot()
    assert snap.measured is not None
    mm, deg = pose_error(snap.measured.pose, goal)
    assert mm < 0.5 and deg < 0.1, (mm, deg)
    kinds = rec.kinds()
    assert EventKind.GOAL_ACCEPTED in kinds and EventKind.GOAL_FINISHED in kinds
    finished = [e for e in rec.events if e.kind is EventKind.GOAL_FINISHED]
    assert finished[-1].data["result"] == "arrived" and finished[-1].data["id"] == accepted.id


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


async def test_a_goal_from_rest_leaves_without_waiting_for_the_next_state(controller: Controller) -> None:
    await controller.enable()
    core = controller.core
    written = record_setpoints(controller)
    accepted_at: list[float] = []
    controller.add_listener(on_event=lambda e: accepted_at.append(core.mcu_time)
                            if e.kind is EventKind.GOAL_ACCEPTED else None)
    hold = core.commander.angles.copy()
    await wait_until(lambda: len(written) >= 2, what="the hold answered")
    await controller.submit_goal(Pose.from_xyzrpy(0.006, 0.0, 0.150, 0.0, 0.0, math.radians(2)))
    trajectory, t0 = core.commander.trajectory, core.commander.t0
    assert trajectory is not None
    await wait_until(lambda: len(written) > 20 and written[-1][0] > accepted_at[0] + 0.02, what="ticks on the path")

    moving = [(t, clock, angles) for t, clock, angles in written if not np.array_equal(angles, hold)]
    # Written at the goal's acceptance, a second answer to the STATE already answered with the hold: the MCU
    # applies the newest SETPOINT at its next tick, so the path leaves a tick earlier than the next answer would.
    assert moving[0][0] == accepted_at[0]
    assert [np.array_equal(angles, hold) for t, _, angles in written if t == accepted_at[0]] == [True, False]
    # It is the path's first step (the path starts a tick back), and the answers to the next STATEs carry on
    # along the path from it, one MCU time each: no step repeated.
    assert 0 < moving[0][1] - t0 < 2.0 / SETTINGS.rate_hz  # the MCU's last period
    times = [t for t, _, _ in moving[:4]]
    assert times == sorted(set(times))
    for _, clock, angles in moving[:4]:
        expected = inverse(GEOMETRY, trajectory.sample(clock - t0).pose).drive_angles
        assert np.allclose(angles, expected, atol=1e-6), (clock - t0, angles, expected)


async def test_a_replacement_switches_a_little_after_the_oldest_recent_plan_arrived(controller: Controller) -> None:
    period = 1.0 / SETTINGS.rate_hz
    core = controller.core
    await controller.enable()
    assert core.lead.seconds == pytest.approx(0.02)  # nothing measured yet: the cautious first lead
    await controller.submit_goal(Pose.from_xyzrpy(0.020, 0.0, 0.150, 0.0, 0.0, 0.0))  # ~0.45 s long
    # From the age of that plan at its install (MCU time since the tick it was planned from).
    ages = core.lead.ages
    assert len(ages) == 1 and ages[0] >= 0
    assert core.lead.seconds == pytest.approx(max(ages[0] + period, 2 * period))

    # A replacement while moving switches that far past the tick it was planned from.
    await asyncio.sleep(0.1)
    lead = core.lead.seconds
    basis = core.basis
    assert basis.command.trajectory is not None  # still moving
    planned = plan_goal(GEOMETRY, basis, Pose.from_xyzrpy(-0.004, 0.0, 0.150, 0.0, 0.0, 0.0), None, False, lead)
    assert planned is not None and planned.switch_at == pytest.approx(basis.command.time + lead)
    # Installed too late (the old path already passed the switch): refused for a new plan, whose lead doubles.
    await wait_until(lambda: core.commander.time >= planned.switch_at, what="the switch time passing")
    assert not controller.commands.usable(planned)
    assert core.lead.seconds >= 2 * lead
    await wait_until(lambda: controller.mode is Mode.ENABLED, what="goal reached")


async def test_goal_refused_when_not_enabled(controller: Controller) -> None:
    with pytest.raises(NotEnabled, match="not enabled"):
        await controller.submit_goal(GEOMETRY.home)
    assert controller.mode is Mode.DISABLED


async def test_unreachable_goal_refused_and_nothing_moves(sim: PtySimulator, controller: Controller) -> None:
    await controller.enable()
    before = controller.snapshot().commanded
    with pytest.raises(PathRefused) as info:
        await controller.submit_goal(Pose.from_xyzrpy(0, 0, 0.25, 0, 0, 0))
    assert info.value.arms and info.value.reasons and 0 <= info.value.at <= 1
    await asyncio.sleep(0.1)
    snap = controller.snapshot()
    assert snap.mode is Mode.ENABLED and snap.goal is None
    assert before is not None and snap.commanded is not None
    assert np.allclose(snap.commanded.drive_angles, before.drive_angles)


async def test_disable_keeps_forward_kinematics_flowing(sim: PtySimulator, controller: Controller) -> None:
    await controller.enable()
    await controller.submit_goal(Pose.from_xyzrpy(0.0, 0.0, 0.160, 0, 0, 0))
    await wait_until(lambda: controller.mode is Mode.ENABLED, what="goal reached")
    await controller.disable()
    assert controller.mode is Mode.DISABLED
    await wait_until(lambda: not sim.mcu.enabled, what="MCU disabled")
    seq = controller.snapshot().sequence
    await wait_until(lambda: controller.snapshot().sequence > seq + 20, what="STATE frames while disabled")
    snap = controller.snapshot()
    # Limp drives hold where they are, and FK still reads them: the robot is a 6-DOF input device now.
    assert snap.measured is not None and snap.commanded is None
    assert snap.measured.pose.position[2] == pytest.approx(0.160, abs=0.0005)


async def test_watchdog_trip_faults_and_reset_recovers(sim: PtySimulator, controller: Controller) -> None:
    rec = Recorder(controller)
    await controller.enable()
    # The host stalls (its event loop blocked for 3 watchdog periods): the MCU sees no SETPOINT and trips.
    time.sleep(0.3)
    await wait_until(lambda: controller.mode is Mode.FAULT, what="fault")
    snap = controller.snapshot()
    assert snap.fault is not None and snap.fault.code == "mcu_watchdog"
    assert EventKind.FAULT in rec.kinds()
    with pytest.raises(FaultLatched):
        await controller.enable()
    await controller.reset()
    await wait_until(lambda: sim.mcu.fault.name == "NONE", what="fault cleared on the MCU")
    assert controller.mode is Mode.DISABLED and controller.snapshot().fault is None
    await controller.enable()
    assert controller.mode is Mode.ENABLED


async def test_stalled_drive_trips_tracking_error(sim: PtySimulator) -> None:
    c = make_controller(sim.port, ControllerSettings(rate_hz=250, tracking_error=math.radians(2),
                                                     tracking_error_time=0.05))
    await c.start()
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED)
        await c.enable()
        sim.faults.stall(2)
        await c.submit_goal(Pose.from_xyzrpy(0.0, 0.0, 0.160, 0, 0, 0))
        await wait_until(lambda: c.mode is Mode.FAULT, what="tracking fault")
        fault = c.snapshot().fault
        assert fault is not None and fault.code == "tracking_error"
        # The DISABLE is on the wire when the mode changes; the simulated MCU applies it on its own thread.
        await wait_until(lambda: not sim.mcu.enabled, timeout=1.0, what="drives disabled by the fault")
    finally:
        await c.close()


async def test_stop_decelerates_and_holds(controller: Controller) -> None:
    rec = Recorder(controller)
    await controller.enable()
    await controller.submit_goal(Pose.from_xyzrpy(0.015, 0, 0.153, 0, 0, 0), duration=2.0)
    await asyncio.sleep(0.5)
    await controller.stop()
    await wait_until(lambda: controller.mode is Mode.ENABLED, what="stopped")
    snap = controller.snapshot()
    assert snap.commanded is not None
    x = snap.commanded.pose.position[0]
    assert 0.0 < x < 0.015  # stopped part way, not at the goal
    await asyncio.sleep(0.2)
    assert controller.snapshot().commanded.pose.position[0] == pytest.approx(x, abs=1e-9)  # type: ignore[union-attr]
    assert [e.data["result"] for e in rec.events if e.kind is EventKind.GOAL_FINISHED] == ["stopped"]


async def test_mcu_reset_reconnects_with_its_fault_latched_until_reset(sim: PtySimulator,
                                                                         controller: Controller) -> None:
    await controller.enable()
    sim.faults.reset()
    await wait_until(lambda: controller.mode is not Mode.ENABLED, what="reset noticed")
    await wait_until(lambda: controller.snapshot().link.reconnects >= 1 and controller.mode is Mode.FAULT,
                     timeout=15, what="reconnected")
    fault = controller.snapshot().fault
    assert fault is not None and fault.code == "mcu_reset"  # the cause, kept across the reconnect
    assert not sim.mcu.enabled
    with pytest.raises(FaultLatched):
        await controller.enable()
    await controller.reset()
    assert controller.mode is Mode.DISABLED and controller.snapshot().fault is None


async def test_tcp_link_loss_and_restart() -> None:
    sim = TcpSimulator(seed=5).start()
    host, port = sim.address
    c = make_controller(sim.url)
    await c.start()
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected over TCP")
        await c.enable()
        sim.stop()
        await wait_until(lambda: c.mode is Mode.DISCONNECTED, what="disconnected")
        with pytest.raises(NotConnected):
            await c.enable()
        sim = TcpSimulator(host, port, seed=6).start()
        await wait_until(lambda: c.mode is Mode.DISABLED, timeout=15, what="reconnected")
        assert c.snapshot().link.reconnects == 1
        assert not sim.mcu.enabled  # never enabled by itself after a reconnect
    finally:
        await c.close()
        sim.stop()


async def test_close_sends_disable_on_the_wire(sim: PtySimulator) -> None:
    c = make_controller(sim.port)
    await c.start()
    await wait_until(lambda: c.mode is Mode.DISABLED)
    await c.enable()
    await wait_until(lambda: sim.mcu.enabled, what="MCU enabled")
    await c.close()
    await wait_until(lambda: not sim.mcu.enabled, what="MCU disabled by close()")
    assert sim.mcu.fault.name == "NONE"



async def test_core_on_its_own_thread_runs_goals_and_calls_listeners_there(sim: PtySimulator) -> None:
    c = make_controller(sim.port)
    await c.start(own_thread=True)
    try:
        threads: set[str] = set()
        c.add_listener(on_state=lambda _s: threads.add(threading.current_thread().name))
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected and disabled")
        await c.enable()  # awaited from this loop, run on the core's
        goal = Pose.from_xyzrpy(0.006, 0.004, 0.152, math.radians(2), 0.0, math.radians(-3))
        accepted = await c.submit_goal(goal)
        assert accepted.duration > 0
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached")
        assert threads == {"hexapod-default-core"}
        latency = c.last_goal_latency
        assert latency is not None and 0 < latency[1] < latency[0]  # planning is part of request → first SETPOINT
        await asyncio.sleep(0.3)
        snap = c.snapshot()
        assert snap.measured is not None
        mm, deg = pose_error(snap.measured.pose, goal)
        assert mm < 0.5 and deg < 0.1, (mm, deg)
    finally:
        await c.close()
    # close() disabled the drives and stopped the core's thread; a second close is harmless.
    await wait_until(lambda: not sim.mcu.enabled, what="MCU disabled by close()")
    assert not any(t.name == "hexapod-default-core" for t in threading.enumerate())
    await c.close()
    with pytest.raises(ControllerError, match="thread has stopped"):
        await c.enable()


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


async def test_with_its_own_thread_the_core_installs_goals_planned_on_the_callers_thread(
    sim: PtySimulator, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.core.planning

    planned_on: list[str] = []
    real_plan = service.core.planning.plan

    def recording_plan(*args: object, **kwargs: object) -> object:
        planned_on.append(threading.current_thread().name)
        return real_plan(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(service.core.planning, "plan", recording_plan)
    async with enabled_on_its_own_thread(sim) as c:
        core = c.core
        del planned_on[:]  # the warm-up plan of `start` (service.core.planning.warm_up), on this thread too
        goal = Pose.from_xyzrpy(0.006, 0.004, 0.152, math.radians(2), 0.0, math.radians(-3))
        await c.submit_goal(goal)
        # Planned once, here, and installed as it was: no second plan on the core's behalf.
        assert planned_on == [threading.current_thread().name]
        # Replacing it while it moves: planned here from the core's last tick, taking over without a jump.
        await asyncio.sleep(0.1)
        await c.submit_goal(Pose.from_xyzrpy(-0.004, 0.0, 0.150, 0.0, 0.0, 0.0))
        assert planned_on == [threading.current_thread().name] * 2
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached")

        # A plan from a state the core has left is not used: the core plans again, from where it is now. Here the
        # stale state is a start the path cannot leave (rods too short at z = 0.25 m), so the stale plan is a
        # refusal, which must not reach the caller either.
        basis = core.basis
        stale_command = basis.command._replace(pose=Pose.from_xyzrpy(0.0, 0.0, 0.25, 0.0, 0.0, 0.0))
        near = Pose.from_xyzrpy(0.002, 0.0, 0.150, 0.0, 0.0, 0.0)
        refused = plan_goal(GEOMETRY, basis._replace(generation=basis.generation - 1, command=stale_command), near,
                            None, False, core.lead.seconds)
        assert refused is not None and isinstance(refused.error, PathRefused)
        planned_on.clear()

        accepted = await c._hand_over(refused, near, None, False, time.perf_counter())
        assert len(planned_on) == 1 and planned_on[0] not in (threading.current_thread().name, "hexapod-default-core")
        assert accepted.duration > 0
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached")

        # Limits reloaded (SIGHUP) after a plan was made: that plan is not installed, the goal is planned again
        # under the new ones.
        slow = MotionLimits(linear_speed=0.01)
        back = Pose.from_xyzrpy(-0.004, 0.002, 0.150, 0.0, 0.0, 0.0)
        before_reload = plan_goal(GEOMETRY, core.basis, back, None, False, core.lead.seconds)
        assert before_reload is not None and before_reload.trajectory is not None
        await c.set_limits(slow)
        planned_on.clear()

        accepted = await c._hand_over(before_reload, back, None, False, time.perf_counter())
        assert len(planned_on) == 1
        assert accepted.duration > 1.5 * before_reload.trajectory.duration
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached", timeout=20.0)

        # From the current state, the same refusal is the answer, and nothing moves.
        current = core.basis
        far = Pose.from_xyzrpy(0.0, 0.0, 0.25, 0.0, 0.0, 0.0)
        with pytest.raises(PathRefused):
            await c.submit_goal(far)
        assert c.mode is Mode.ENABLED and core.commander.trajectory is None
        assert core.commander.pose is current.command.pose


async def test_goals_sent_together_to_a_core_on_its_own_thread_replace_each_other_without_a_jump(
    sim: PtySimulator,
) -> None:
    async with enabled_on_its_own_thread(sim) as c:
        rec = Recorder(c)  # its listener runs on the core's thread; list.append is safe from there
        first = Pose.from_xyzrpy(0.008, 0.0, 0.150, 0.0, 0.0, math.radians(3))
        second = Pose.from_xyzrpy(-0.006, 0.004, 0.152, math.radians(-2), 0.0, 0.0)
        # Both are planned from the same published state; the second must be planned again from the first's path.
        a, b = await asyncio.gather(c.submit_goal(first), c.submit_goal(second))
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached")
        replaced = [e.data for e in rec.events if e.kind is EventKind.GOAL_REPLACED]
        assert replaced == [{"id": a.id, "by": b.id}]
        finished = [e.data for e in rec.events if e.kind is EventKind.GOAL_FINISHED]
        assert finished == [{"id": b.id, "result": "arrived"}]  # the first was replaced, not finished
        # The commanded pose never jumps: per tick, no more than the speed limits allow (with slack for rounding).
        commanded = [snap.commanded.pose for snap in rec.states if snap.commanded is not None]
        steps = [np.linalg.norm(q.position - p.position) for p, q in itertools.pairwise(commanded)]
        period = 1.0 / SETTINGS.rate_hz
        assert max(steps) <= 1.05 * MotionLimits().linear_speed * period * 2  # two periods: a late tick
        assert commanded[-1].position == pytest.approx(second.position, abs=1e-9)


async def test_a_goal_planned_here_waits_for_one_the_core_is_planning_again_and_replaces_it(
    sim: PtySimulator, monkeypatch: pytest.MonkeyPatch
) -> None:
    import service.controller

    async with enabled_on_its_own_thread(sim) as c:
        core = c.core
        caller = threading.current_thread()
        real_plan_goal = service.controller.plan_goal

        def slow_off_the_caller(*args: object) -> object:
            if threading.current_thread() is not caller:
                time.sleep(0.2)  # the core's own replan of the first goal, still running when the second comes
            return real_plan_goal(*args)  # type: ignore[arg-type]

        monkeypatch.setattr(service.controller, "plan_goal", slow_off_the_caller)
        first = Pose.from_xyzrpy(0.006, 0.0, 0.150, 0.0, 0.0, 0.0)
        second = Pose.from_xyzrpy(-0.004, 0.003, 0.151, 0.0, 0.0, math.radians(2))
        basis = core.basis
        stale = real_plan_goal(GEOMETRY, basis._replace(generation=basis.generation - 1), first, None, False,
                               core.lead.seconds)
        assert stale is not None
        first_goal = asyncio.create_task(c._hand_over(stale, first, None, False, time.perf_counter()))
        assert c._goal_lock is not None
        await wait_until(c._goal_lock.locked, what="the core planning the first goal again")
        b = await c.submit_goal(second)
        a = await first_goal
        # Installed in the order they were sent, each replacing the one before: the second is the goal.
        assert core.goals.current is not None and core.goals.current[0] == b.id != a.id
        assert core.goals.current[1].position == pytest.approx(second.position)
        await wait_until(lambda: c.mode is Mode.ENABLED, what="goal reached")


async def test_fifo_priority_applies_to_the_core_thread_alone_or_warns(
    sim: PtySimulator, caplog: pytest.LogCaptureFixture
) -> None:
    c = make_controller(sim.port)
    await c.start(own_thread=True, fifo_priority=1)
    try:
        await wait_until(lambda: c.mode is Mode.DISABLED, what="connected and disabled")
        core = next(t for t in threading.enumerate() if t.name == "hexapod-default-core")
        assert core.native_id is not None
        if os.sched_getscheduler(core.native_id) == os.SCHED_FIFO:
            assert os.sched_getparam(core.native_id).sched_priority == 1
        else:  # no CAP_SYS_NICE / RLIMIT_RTPRIO here: it must say so and run anyway
            assert "SCHED_FIFO 1 refused" in caplog.text
        assert os.sched_getscheduler(threading.get_native_id()) != os.SCHED_FIFO  # the caller's thread is untouched
    finally:
        await c.close()


async def test_a_config_the_mcu_refuses_is_named_and_the_robot_stays_disconnected(
    sim: PtySimulator, caplog: pytest.LogCaptureFixture
) -> None:
    # A watchdog shorter than two periods is outside the protocol's CONFIG range (the daemon's config refuses
    # it too; settings built in code do not pass through that check).
    c = make_controller(sim.port, ControllerSettings(rate_hz=100, watchdog_ms=5, reconnect_min=0.05,
                                                     reconnect_max=0.2, handshake_timeout=5.0))
    with caplog.at_level("WARNING", logger="service.controller"):
        started = time.monotonic()
        await c.start()
        try:
            await wait_until(lambda: "refused CONFIG" in caplog.text, what="the refusal logged")
            assert time.monotonic() - started < 5.0, "named at once, not after the handshake timeout"
            assert "watchdog_ms=5" in caplog.text
            assert c.mode is Mode.DISCONNECTED
        finally:
            await c.close()
