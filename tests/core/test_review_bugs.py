"""The bugs a design review found, each as the user met it, in memory (tests/core/harness.py).

1. A goal shorter than one tick never ended: the mode stayed `moving`, no `goal_finished`, and stop changed
   nothing. A duration asked for on it was answered 0.0.
2. After a host stall the drives slewed at the servo's own limit: the path was sampled on MCU time, so the first
   SETPOINT after the stall jumped ahead, and a stalled host's burst of SETPOINTs reached the MCU in one tick.
3. A latched fault was erased by the automatic reconnect; a fault the MCU latched before the session was cleared
   silently at connect.
(4, the exception an MCU reset raised out of the tick, is tests/core/test_containment.py.)
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from kinematics import Pose
from protocol import PROTOCOL_VERSION, Config, Enable, FaultCode, Frame, Hello, Message
from service.model import EventKind, FaultLatched, Mode
from service.sim import SimulatedMCU
from service.trajectory import GoalTooFast, MotionLimits
from tests.core.harness import SETTINGS, CoreHarness, applied_violations, setpoint_violations


@pytest.fixture
def h() -> Iterator[CoreHarness]:
    harness = CoreHarness()
    try:
        harness.connect()
        assert harness.finish(harness.start("enable")) is None
        yield harness
    finally:
        harness.close()


def goal_results(h: CoreHarness) -> list[tuple[str, str]]:
    return [(r.event.kind.value, str(r.event.data.get("result", ""))) for r in h.events
            if r.event.kind in (EventKind.GOAL_ACCEPTED, EventKind.GOAL_FINISHED)]


def commanded_plus(h: CoreHarness, dx: float) -> Pose:
    pose = h.core.commander.pose
    x, y, z = pose.position
    return Pose.from_xyzrpy(x + dx, y, z, *pose.xyzrpy()[3:])


# ---------------------------------------------------------------------------------------------- 1: goals end

@pytest.mark.parametrize("goal", ["here", "relative zero", "0.1 µm"])
@pytest.mark.parametrize("duration", [None, 0.0005, 1.0])
def test_a_goal_shorter_than_a_tick_ends(h: CoreHarness, goal: str, duration: float | None) -> None:
    relative = goal == "relative zero"
    pose = (Pose.from_xyzrpy(0.0, 0.0, 0.0, 0.0, 0.0, 0.0) if relative
            else commanded_plus(h, 1e-7 if goal == "0.1 µm" else 0.0))
    if goal == "0.1 µm" and duration == 0.0005:
        # 0.1 µm cannot be done in 0.5 ms at the acceleration limits: said so, naming the limit and the fastest.
        with pytest.raises(GoalTooFast, match="linear_accel_mm_s2"):
            h.submit(h.plan(pose, duration=duration, relative=relative))
        return
    accepted = h.submit(h.plan(pose, duration=duration, relative=relative))
    assert accepted is not None
    if duration is not None:
        assert accepted.duration == pytest.approx(duration, rel=1e-9), "the duration asked for, honoured"
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, math.ceil(accepted.duration * SETTINGS.rate_hz) + 3,
                 "the goal's end")
    assert goal_results(h)[-2:] == [("goal_accepted", ""), ("goal_finished", "arrived")]
    assert h.core.goals.current is None and h.mode_reasons()[-1] == "goal reached"


def test_stop_ends_a_goal_whatever_it_is_and_its_ramp_ends_stopped(h: CoreHarness) -> None:
    accepted = h.submit(h.plan(commanded_plus(h, 0.006)))
    assert accepted is not None
    h.pump(5)
    assert h.core.modes.mode is Mode.MOVING
    assert h.finish(h.start("stop")) is None
    assert goal_results(h)[-1] == ("goal_finished", "stopped")
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 100, "the stop's ramp to end")
    assert h.mode_reasons()[-1] == "stopped"  # not "goal reached": no goal was reached


def test_stop_right_after_a_goal_from_rest_ends_it(h: CoreHarness) -> None:
    """Stopped at its first step (its velocity still zero): the ramp is zero long and ends at the next tick."""
    assert h.submit(h.plan(commanded_plus(h, 0.006))) is not None
    assert h.finish(h.start("stop")) is None
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 3, "stopped")
    assert goal_results(h)[-1] == ("goal_finished", "stopped")


# ---------------------------------------------------------------------------------------------- 2: the clamp

@pytest.mark.parametrize("stall_ticks", [3, 6, 9])
def test_after_a_host_stall_the_path_is_rejoined_within_the_clamp(h: CoreHarness, stall_ticks: int) -> None:
    """The host reads nothing for a while mid-goal (a stall shorter than the MCU's watchdog), then the whole
    backlog at once: the MCU's drives never move more than a clamp step in one tick, the path resumes where it
    stopped (late by the stall), and the goal still arrives where it was going."""
    target = commanded_plus(h, 0.008)
    accepted = h.submit(h.plan(target))
    assert accepted is not None
    h.pump(round(0.4 * accepted.duration * SETTINGS.rate_hz))
    link = h.link
    assert link is not None
    link.pause_until(h.loop.time() + stall_ticks * h.period)  # the host is away: frames wait in the OS
    h.pump(stall_ticks + 1)
    assert h.core.commander.delay == pytest.approx((stall_ticks - 1) * h.period, abs=h.period / 2)
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 400, "the goal's end")
    assert not applied_violations(h.applied, h.period)
    assert not setpoint_violations(h.written, h.core.geometry, h.period)
    assert goal_results(h)[-1] == ("goal_finished", "arrived")
    np.testing.assert_allclose(h.core.commander.pose.position, target.position, atol=1e-9)


# ---------------------------------------------------------------------------------------------- 3: faults stay

def test_a_fault_latched_before_a_reconnect_stays_latched_until_reset(h: CoreHarness) -> None:
    """The MCU goes silent mid-goal: stale_mcu latches, the link is started over, and after the reconnect the
    fault is still there, with its cause; enable is refused until a reset."""
    assert h.submit(h.plan(commanded_plus(h, 0.006))) is not None
    h.pump(3)
    h.wire.block = lambda message: True  # the MCU hears nothing ...
    h.wire.up_delay = 10_000  # ... and says nothing
    h.pump_until(lambda: h.core.modes.mode is Mode.FAULT, 30, "stale_mcu")
    assert h.faults() == ["stale_mcu"]
    h.pump_until(lambda: h.core.modes.mode is Mode.DISCONNECTED, 60, "the link started over")
    h.wire.block, h.wire.up_delay = None, 0
    h.pump_until(lambda: h.connections == 2, 60, "reconnected")
    h.pump(3)
    assert h.core.modes.mode is Mode.FAULT
    assert h.core.fault is not None and h.core.fault.code == "stale_mcu"
    assert isinstance(h.finish(h.start("enable")), FaultLatched)
    assert h.finish(h.start("reset")) is None
    assert h.core.modes.mode is Mode.DISABLED and h.core.fault is None
    assert h.finish(h.start("enable")) is None


def test_a_fault_the_mcu_latched_before_the_session_is_reported_as_one() -> None:
    """A host that went away with the drives on: the MCU's watchdog latched. The next session reports it as a
    fault, saying it predates the session, and keeps it until a reset."""
    mcu = SimulatedMCU(noise_counts=0.0)
    before_us: list[Message] = [Hello(*PROTOCOL_VERSION), Config(100, 100), Enable()]
    for seq, message in enumerate(before_us):
        mcu.handle(Frame(seq, message))
    mcu.advance_ns(200_000_000)
    assert mcu.fault is FaultCode.WATCHDOG
    h = CoreHarness(mcu=mcu)
    try:
        h.supervisor_task = h.loop.create_task(h.supervisor.run())
        h.pump_until(lambda: h.core.modes.mode is Mode.FAULT, 30, "connected, in fault")
        (fault,) = [r.event for r in h.events if r.event.kind is EventKind.FAULT]
        assert fault.data["code"] == "mcu_watchdog" and fault.data["predates_session"] is True
        assert "before this session" in str(fault.data["message"])
        h.pump(20)
        assert h.core.modes.mode is Mode.FAULT and mcu.fault is FaultCode.WATCHDOG  # nothing cleared it silently
        assert h.finish(h.start("reset")) is None
        assert h.core.modes.mode is Mode.DISABLED and mcu.fault is FaultCode.NONE
    finally:
        h.close()


def test_states_that_arrive_together_move_the_drives_one_step_in_the_tick(h: CoreHarness) -> None:
    """Frames held up on the way (a USB hiccup) arrive together, each read on its own: each is answered, but the
    MCU applies only the last answer at its next tick, so only the first may move the path on."""
    target = commanded_plus(h, 0.008)
    accepted = h.submit(h.plan(target))
    assert accepted is not None
    h.pump(5)
    # Drives slower than the path planned for them (a reload): the clamp bites, every SETPOINT a full step.
    h.core_commands.set_limits(MotionLimits(drive_speed=math.radians(20.0)))
    h.pump(2)
    h.wire.up_delay = 3
    h.pump(3)
    h.wire.up_delay = 0  # the three STATEs in flight arrive in this tick, with its own
    h.pump(1)
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 400, "the goal's end")
    assert not applied_violations(h.applied, h.period)
    np.testing.assert_allclose(h.core.commander.pose.position, target.position, atol=1e-9)
