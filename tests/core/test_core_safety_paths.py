"""The control core's safety paths, one test each, in memory (tests/core/harness.py): the check that refuses to
enable outside the drive limits, the ENABLE confirmation timeout, the last-line clamp on drive speed and limits,
`ik_failed`, `mcu_disabled`, and replayed STATEs, which must neither move time nor end a goal early; the MCU's
clock wrapping mid-goal; and two bugs the core machine found (a reset racing a reconnect, goals left open).

Each of the first seven fails when the check it is about is taken out of the core.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

import service.core.commander as commander_module
from kinematics import Geometry, IKSolution, Pose, forward, inverse
from protocol import (
    Disable,
    Enable,
    FaultCode,
    Frame,
    Setpoint,
)
from service.model import ControllerError, EventKind, FaultLatched, Mode, NotConnected, StateSnapshot
from service.sim import SimulatedMCU
from service.trajectory import TrajectorySample, Twist
from tests.core.harness import SETTINGS, WIRE_STEP, CoreHarness, setpoint_violations

GEOMETRY = Geometry.default()
HOME = GEOMETRY.home
TIMEOUT_TICKS = round(SETTINGS.handshake_timeout * SETTINGS.rate_hz)


def near_home(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
              yaw: float = 0.0) -> Pose:
    """Home moved by (mm, deg)."""
    x, y, z = HOME.position
    return Pose.from_xyzrpy(x + dx * 1e-3, y + dy * 1e-3, z + dz * 1e-3, *np.radians([roll, pitch, yaw]))


@dataclass(frozen=True)
class HandMade:
    """A "trajectory" no planner would pass: `start` up to `leave` s, then `goal` at once (a jump). `duration`
    s long (then done)."""

    start: Pose
    goal: Pose
    duration: float = 0.05
    leave: float = 0.0

    def sample(self, t: float) -> TrajectorySample:
        return TrajectorySample(self.goal if t > self.leave else self.start, Twist.zero(), t >= self.duration)


@pytest.fixture
def harness() -> Iterator[CoreHarness]:
    h = CoreHarness()
    try:
        h.connect()
        yield h
    finally:
        h.close()


def enabled(h: CoreHarness) -> CoreHarness:
    """`h` with the drives on and the ENABLE confirmed."""
    assert h.finish(h.start("enable")) is None
    assert h.core.modes.mode is Mode.ENABLED and h.mcu.enabled
    return h


def violations(h: CoreHarness) -> list[str]:
    return setpoint_violations(h.written, h.core.geometry, h.period)


def test_enable_outside_the_drive_limits_is_refused_naming_the_drive_and_sends_nothing() -> None:
    # A bench whose lower drive limit is -19°, resting with drive 5 at -20°: its forward kinematics converge,
    # so only the limit check stands between this and powering a drive outside its range.
    mapping = GEOMETRY.to_mapping()
    mapping["drive_limits"] = [-19.0, 80.0]
    geometry = Geometry.from_mapping(mapping)
    resting = inverse(GEOMETRY, near_home(dz=-6, roll=4)).drive_angles
    assert math.degrees(resting[5]) < -19.5 and all(math.degrees(a) > -19.0 for a in resting[:5])
    h = CoreHarness(geometry=geometry, mcu=SimulatedMCU(noise_counts=0.0, initial_angles=resting))
    try:
        h.connect()
        h.pump(3)
        assert h.core.measure.reading() is not None
        before = len(h.written)
        run = h.start("enable")
        h.pump(3)
        exc = run.task.exception()
        assert isinstance(exc, ControllerError)
        assert exc.args[0].startswith("cannot enable: drive 5 at -20.")
        assert "outside the drive limits [-19.00°, 80.00°]" in exc.args[0]
        assert h.written[before:] == []  # no ENABLE, no SETPOINT
        assert h.core.modes.mode is Mode.DISABLED and not h.mcu.enabled
    finally:
        h.close()


def test_an_enable_the_mcu_never_confirms_turns_the_drives_off_at_the_timeout(harness: CoreHarness) -> None:
    h = harness
    h.wire.block = lambda message: isinstance(message, Enable)  # lost on the way: the MCU never powers up
    run = h.start("enable")
    assert h.core.modes.enabled  # until confirmed or timed out
    h.pump(TIMEOUT_TICKS - 1)
    assert not run.task.done() and h.core.modes.enabled
    exc = h.finish(run, max_ticks=3)
    assert isinstance(exc, ControllerError) and "did not confirm ENABLE" in str(exc)
    assert h.core.modes.mode is Mode.DISABLED
    assert h.mode_reasons()[-1] == "MCU did not confirm ENABLE"
    disables = h.sent(Disable, since=run.tick + 1)
    assert disables and disables[0].mode is Mode.ENABLED  # written as the drives were turned off
    h.pump(5)
    assert h.sent(Setpoint, since=disables[0].tick + 1) == []
    assert not h.mcu.enabled and violations(h) == []


def test_a_jumping_trajectory_is_clamped_to_the_drive_speed_and_the_pose_follows_the_clamped_angles(
        harness: CoreHarness) -> None:
    h = enabled(harness)
    goal = near_home(dx=6, dz=5, roll=3)
    target = inverse(GEOMETRY, goal).drive_angles
    hold = h.core.commander.angles.copy()
    step = h.core.limits.drive_speed * h.period
    assert float(np.max(np.abs(target - hold))) > 3 * step  # a jump: several ticks' worth at full drive speed
    snapshots: list[StateSnapshot] = []
    h.core.listeners.add(on_state=snapshots.append)
    accepted = h.install_trajectory(HandMade(h.core.commander.pose, goal))
    h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 40, "the jump to end")
    assert violations(h) == []
    moves = h.setpoint_angles()
    jumps = [float(np.max(np.abs(b - a))) for a, b in itertools.pairwise(moves)]
    assert max(jumps) >= step - WIRE_STEP  # the clamp bit: full-speed steps, no more
    assert np.allclose(moves[-1], target, atol=WIRE_STEP)
    for snap in snapshots:  # the pose reported is the one the clamped drives were told
        if snap.commanded is not None:
            fk = forward(GEOMETRY, np.array(snap.commanded.drive_angles), seed=snap.commanded.pose)
            assert np.allclose(fk.pose.xyzrpy(), snap.commanded.pose.xyzrpy(), atol=1e-7)
    finished = [r.event for r in h.events if r.event.kind is EventKind.GOAL_FINISHED]
    assert [(e.data["id"], e.data["result"]) for e in finished] == [(accepted.id, "arrived")]


def test_ik_that_leaves_the_drive_limits_is_clamped_to_them(harness: CoreHarness,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    h = enabled(harness)
    lo, hi = (float(v) for v in GEOMETRY.drive_limits)
    real_inverse = inverse

    def past_the_limit(geometry: Geometry, pose: Pose, seed: object = None) -> IKSolution:
        # An IK that goes wrong for drive 0 (the clamp is the last line whatever IK and the path say).
        ik = real_inverse(geometry, pose)
        joints = ik.joints.copy()
        joints[0, 0] = hi + math.radians(10.0)
        return IKSolution(joints[:, 0], joints, ik.iterations)

    monkeypatch.setattr(commander_module, "inverse", past_the_limit)
    pose = h.core.commander.pose
    h.install_trajectory(HandMade(pose, pose, duration=1.0))
    h.pump(60)  # 3.6° a tick at full drive speed: long enough to reach the limit from 0
    assert violations(h) == []
    drive0 = [float(angles[0]) for angles in h.setpoint_angles()]
    assert max(drive0) == pytest.approx(hi, abs=WIRE_STEP)  # pinned at the limit, not past it
    assert lo <= min(drive0)


def test_an_unreachable_pose_on_an_installed_trajectory_faults_ik_failed_and_turns_the_drives_off(
        harness: CoreHarness) -> None:
    h = enabled(harness)
    unreachable = near_home(dz=200)
    with pytest.raises(ValueError, match=r"rod too (short|long)"):
        inverse(GEOMETRY, unreachable)
    pose = h.core.commander.pose
    h.install_trajectory(HandMade(pose, unreachable, duration=1.0, leave=3 * h.period))
    h.pump(6)
    assert h.faults() == ["ik_failed"]
    assert h.core.modes.mode is Mode.FAULT
    fault_tick = next(r.tick for r in h.events if r.event.kind is EventKind.FAULT)
    assert h.sent(Disable, since=fault_tick)
    assert h.sent(Setpoint, since=fault_tick + 1) == []
    assert not h.mcu.enabled and violations(h) == []


def test_the_mcu_turning_its_drives_off_after_confirming_faults_mcu_disabled(harness: CoreHarness) -> None:
    h = enabled(harness)
    h.pump(3)
    h.mcu.handle(Frame(0, Disable()))  # the firmware powers down by itself; the host did not ask
    h.pump(2)
    assert h.faults() == ["mcu_disabled"]
    assert h.core.modes.mode is Mode.FAULT
    fault_tick = next(r.tick for r in h.events if r.event.kind is EventKind.FAULT)
    assert h.sent(Disable, since=fault_tick)
    assert h.sent(Setpoint, since=fault_tick + 1) == []


def test_replayed_states_never_move_time_back_nor_end_a_goal_early(harness: CoreHarness) -> None:
    h = enabled(harness)
    goal = near_home(dx=5, dy=-3, dz=4, yaw=3)
    accepted = h.submit(h.plan(goal))
    assert accepted is not None
    start, ticks = h.tick, math.ceil(accepted.duration / h.period)
    stale_before = h.core.outbox.session.stats.stale_frames if h.core.outbox.session else 0
    replays = 0
    while h.core.modes.mode is Mode.MOVING and h.tick < start + 2 * ticks:
        # Every tick an older STATE again, from 1 up to 25 ticks back (some from before the goal).
        h.wire.up_faults.append(("replay", 1 + (h.tick * 7) % 25))
        replays += 1
        h.pump()
    # The core's MCU time after every frame: one period on per tick, never back nor ahead for a replay.
    times = [t for _, _, t in h.mcu_times if t is not None]
    assert {b - a for a, b in itertools.pairwise(times)} <= {0, round(h.period * 1e6)}
    finished = [r for r in h.events if r.event.kind is EventKind.GOAL_FINISHED]
    assert [(r.event.data["id"], r.event.data["result"]) for r in finished] == [(accepted.id, "arrived")]
    assert finished[0].tick >= start + ticks - 1  # not before the path's end
    assert np.allclose(h.core.commander.pose.xyzrpy(), goal.xyzrpy(), atol=1e-9)
    per_tick = [w.tick for w in h.sent(Setpoint, since=start + 1)]
    assert len(per_tick) == len(set(per_tick))  # one SETPOINT per tick: a replay is not answered
    assert h.core.outbox.session is not None
    assert h.core.outbox.session.stats.stale_frames - stale_before == replays  # each one dropped
    assert violations(h) == [] and h.faults() == []


def test_the_mcu_clock_wrapping_mid_goal_moves_time_on_by_one_period() -> None:
    h = CoreHarness()
    try:
        h.mcu.advance_ns(((1 << 32) - 150_000) * 1000)  # 150 ms before the u32 µs counter wraps
        h.connect()
        enabled(h)
        goal = near_home(dx=10, pitch=3)
        accepted = h.submit(h.plan(goal))
        assert accepted is not None and h.core.mcu_time_us is not None
        assert h.core.mcu_time_us + accepted.duration * 1e6 > 1 << 32  # still moving when the clock wraps
        h.pump_until(lambda: h.core.modes.mode is Mode.ENABLED, 100, "the goal to end")
        assert h.core.mcu_time_us > 1 << 32  # the timeline went on past the wrap
        assert np.allclose(h.core.commander.pose.xyzrpy(), goal.xyzrpy(), atol=1e-9)
        times = [t for _, _, t in h.mcu_times if t is not None]
        steps = {b - a for a, b in itertools.pairwise(times)}
        assert steps == {round(h.period * 1e6)}
        assert violations(h) == [] and h.faults() == []
    finally:
        h.close()


def test_a_reset_landing_between_an_mcu_reset_and_the_reconnect_fails_as_not_connected(harness: CoreHarness) -> None:
    """Found by this harness (it raised the session's LocalProtocolError, which the REST layer does not map)."""
    h = enabled(harness)
    h.mcu.reset()
    # The next SETPOINT is NAKed HELLO_REQUIRED: the core faults and the link is to be started over. A reset
    # from the API already queued on the loop runs before the supervisor does.
    run = h.start("reset", now=False)
    assert h.faults() == ["mcu_reset"]
    h.pump_until(run.task.done, 50, "the reset to end")
    assert isinstance(run.task.exception(), NotConnected)
    # Reconnected, the fault is still latched, with its cause, until a reset that can reach the MCU clears it.
    assert h.pump_until(lambda: h.connections == 2, 50, "reconnected") > 0
    assert h.core.modes.mode is Mode.FAULT and h.core.fault is not None and h.core.fault.code == "mcu_reset"
    assert h.finish(h.start("reset")) is None
    assert h.core.modes.mode is Mode.DISABLED and h.core.fault is None


def goal_events(h: CoreHarness) -> list[tuple[str, str, str]]:
    """(kind, id, result or "") of the goal events so far."""
    return [(r.event.kind.value, str(r.event.data["id"]), str(r.event.data.get("result", ""))) for r in h.events
            if r.event.kind in (EventKind.GOAL_ACCEPTED, EventKind.GOAL_FINISHED, EventKind.GOAL_REPLACED)]


def test_a_goal_accepted_before_an_enable_that_times_out_is_finished(harness: CoreHarness) -> None:
    """Found by this harness: the goal was left open (no goal_finished, `core.goals.current` still set)."""
    h = harness
    h.wire.block = lambda message: isinstance(message, Enable)
    run = h.start("enable")
    accepted = h.submit(h.plan(near_home(dx=8)))  # the mode is enabled until the confirmation fails
    assert accepted is not None
    assert isinstance(h.finish(run), ControllerError) and h.core.modes.mode is Mode.DISABLED
    assert goal_events(h) == [("goal_accepted", accepted.id, ""), ("goal_finished", accepted.id, "disabled")]
    assert h.core.goals.current is None


def test_a_goal_accepted_before_an_enable_the_mcu_refuses_is_finished(harness: CoreHarness) -> None:
    """Found by this harness, as the timeout's case above."""
    h = harness
    # The MCU latches a fault right after its last STATE, before it gets our ENABLE: its NAK (FAULT_LATCHED)
    # comes before the first STATE that shows the fault. (No public way to make the simulator do that.)
    h.mcu._fault = FaultCode.OVERCURRENT
    run = h.start("enable")
    accepted = h.submit(h.plan(near_home(dx=8)))
    assert accepted is not None
    assert isinstance(h.finish(run), FaultLatched)  # NAK FAULT_LATCHED
    assert "the MCU refused ENABLE: FAULT_LATCHED" in h.mode_reasons()
    assert goal_events(h) == [("goal_accepted", accepted.id, ""), ("goal_finished", accepted.id, "disabled")]
    assert h.core.goals.current is None
    assert h.faults() == ["mcu_overcurrent"]  # then its STATE, while disabled


def test_a_stalled_drive_faults_even_while_forward_kinematics_fails(
        harness: CoreHarness, monkeypatch: pytest.MonkeyPatch) -> None:
    # The pots still give the drive angles when FK finds no pose for them (a pot fault can do that): the tracking
    # check must go on from the angles, not lapse with the pose.
    import service.core.measure as core_module
    from kinematics import ForwardKinematicsDiverged

    h = enabled(harness)

    def no_pose(*args: object, **kwargs: object) -> object:
        raise ForwardKinematicsDiverged("no pose near the seed (test)", 20, 1.0)

    monkeypatch.setattr(core_module, "forward", no_pose)
    h.mcu.stall(2)
    h.submit(h.plan(near_home(dx=12, dz=6)))
    h.pump_until(lambda: h.core.modes.mode is Mode.FAULT, 400, "the tracking fault")
    assert h.faults() == ["tracking_error"]
    assert h.core.measure.reading() is None  # FK gave nothing throughout
