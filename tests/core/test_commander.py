"""The commander's last line of safety, tick by tick: drive limits, the per-tick drive-speed clamp, the commanded
pose as the forward kinematics of the commanded angles, arrival only at the end pose, and the path clock that
advances at most one period per command (a stalled host is not a jump).

Trajectories come from `plan` (goals near home, replaced, stopped and re-limited at random points) and are also
built by hand (`_Jump`, `_Unreachable`) to bypass the planner's whole-path check: the clamp must hold whatever a
trajectory says.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from kinematics import KinematicsError, Pose, inverse
from service.core.commander import Advance, Commander
from service.trajectory import MotionLimits, TrajectoryError, plan
from tests.core.commander_helpers import (
    GEOMETRY,
    HOME,
    LIMITS,
    PERIOD,
    PROPERTY,
    Ticks,
    _home_joints,
    _Jump,
    _moving,
    _schedule,
    held,
    near_home,
)

# ---------------------------------------------------------------------------------------------- planned goals

# Goals within ±5 mm and ±2.5° of home, so that the wanted path never runs more than forward kinematics'
# assembly-mode window (20 mm, 10°) ahead of the clamped command (a few mm here); beyond it the commanded pose
# goes wrong: test_jump_far_commanded_pose_is_fk_of_angles.
_MM = st.floats(-5.0, 5.0, allow_nan=False)
_DEG = st.floats(-2.5, 2.5, allow_nan=False)
GOALS = st.builds(near_home, _MM, _MM, _MM, _DEG, _DEG, _DEG)
EVENTS = st.lists(
    st.tuples(st.integers(1, 40), st.sampled_from(["replace", "stop", "slow", "fast"]), GOALS,
              st.floats(30.0, 300.0)),
    max_size=4,
)


def _replace(commander: Commander, goal: Pose, lead_ticks: int = 3) -> None:
    """Replace the motion in force with a plan to `goal`, the way `plan_goal` does: from rest it starts now;
    while moving it takes over a few ticks ahead, from the old trajectory's pose and velocity there."""
    scheduled = commander.scheduled
    old, old_t0 = (commander.trajectory, commander.t0) if scheduled is None else scheduled
    if old is None:
        commander.start(plan(GEOMETRY, commander.pose, goal, LIMITS), commander.time)
        return
    switch_at = max(commander.time + lead_ticks * PERIOD, old_t0)
    sample = old.sample(switch_at - old_t0)
    commander.schedule(plan(GEOMETRY, sample.pose, goal, LIMITS, start_twist=sample.twist), switch_at)


@PROPERTY
@given(goal=GOALS, events=EVENTS)
def test_planned_motion_keeps_every_guarantee(goal: Pose, events: list[tuple[int, str, Pose, float]]) -> None:
    """Planned goals, replaced, stopped and re-limited mid-way (the clamp then bites on a planned path): every
    SETPOINT within the drive limits and a clamp step of the last, the pose the FK of the angles, arrival only
    at the end pose."""
    commander = held()
    ticks = Ticks(commander)
    try:
        _replace(commander, goal)
        for gap, kind, other, speed in events:  # each `gap` ticks after the last
            for _ in range(gap):
                cmd, _ = ticks.tick()
                ticks.check_pose_is_fk(cmd)
            if kind == "replace":
                _replace(commander, other)
            elif kind == "stop":
                commander.stop()
            elif kind == "slow":
                commander.set_limits(MotionLimits(drive_speed=math.radians(speed)))
            else:
                commander.set_limits(LIMITS)
    except TrajectoryError:
        assume(False)
    ticks.until_arrived(5000)
    assert commander.trajectory is None and not commander.moving
    final = commander.angles.copy()
    for _ in range(3):  # holding: the same angles again
        cmd, outcome = ticks.tick()
        assert outcome is Advance.HOLDING
        np.testing.assert_array_equal(cmd.angles, final)


def test_slow_clamp_on_a_planned_path_still_arrives_at_the_goal() -> None:
    """A reload to a tenth of the drive speed after planning: the path runs ahead, the drives follow at the
    clamp, and the goal is reached exactly, never reported before."""
    goal = near_home(5, -3, 4, 2, -2, 1)
    commander = held()
    trajectory = plan(GEOMETRY, HOME, goal, LIMITS)
    commander.start(trajectory, 0.0)
    commander.set_limits(MotionLimits(drive_speed=math.radians(30.0)))
    ticks = Ticks(commander)
    n = ticks.until_arrived(3000)
    assert any(c.clamped for c in ticks.commands)
    assert n * PERIOD > 2 * trajectory.duration and commander.pose == goal


# ---------------------------------------------------------------------------------------------- hand-built paths

JUMP_NEAR = near_home(0, 0, 10)  # reachable, 10 mm up
JUMP_FAR = near_home(30, 0, 10)  # reachable, ~32 mm away: beyond FK's 20 mm window from where the drives are


@pytest.mark.parametrize("goal", [JUMP_NEAR, JUMP_FAR], ids=["near", "far"])
def test_jump_is_clamped_to_the_drive_speed(goal: Pose) -> None:
    """A trajectory that asks for a jump in a microsecond: the drives move one clamp step a tick, and it arrives
    only once the angles are there."""
    commander = held()
    commander.start(_Jump(HOME, goal), 0.0)
    ticks = Ticks(commander)
    n = ticks.until_arrived(1000, fk=False)
    target = inverse(GEOMETRY, goal).drive_angles
    needed = float(np.max(np.abs(target - _home_joints()[0]))) / (LIMITS.drive_speed * PERIOD)
    assert n == math.ceil(needed - 1e-9)
    assert all(c.clamped for c in ticks.commands[:-1]) and not ticks.commands[-1].clamped
    assert ticks.outcomes[:-1] == [Advance.MOVING] * (n - 1)
    np.testing.assert_allclose(commander.angles, target, atol=1e-12)
    assert commander.pose == goal


def test_jump_near_commanded_pose_is_fk_of_angles() -> None:
    commander = held()
    commander.start(_Jump(HOME, JUMP_NEAR), 0.0)
    Ticks(commander).until_arrived(1000, fk=True)


def test_jump_far_commanded_pose_is_fk_of_angles() -> None:
    """When the clamp bites, the commanded pose is the FK of the clamped angles, however far the path jumped."""
    commander = held()
    commander.start(_Jump(HOME, JUMP_FAR), 0.0)
    Ticks(commander).until_arrived(1000, fk=True)


def test_holding_outside_the_drive_limits_commands_inside_them() -> None:
    """Held at angles past a limit (the core refuses to enable there; the commander must not rely on it), the
    SETPOINT is within the limits."""
    commander = Commander(GEOMETRY, LIMITS, PERIOD)
    lo, hi = (float(v) for v in GEOMETRY.drive_limits)
    angles = np.array([hi + math.radians(5.0), lo - math.radians(0.5), 0.0, 0.0, 0.0, 0.0])
    commander.hold(HOME, angles, np.zeros((6, 3)), 0.0)
    cmd = commander.compute(PERIOD)
    assert cmd.sendable
    assert cmd.angles[0] == hi and cmd.angles[1] == lo
    assert all(lo <= a <= hi for a in cmd.angles)


def test_unreachable_trajectory_pose_fails_without_a_setpoint() -> None:
    """IK failing for the trajectory's pose (the `ik_failed` fault): no SETPOINT, and nothing changes."""
    unreachable = near_home(0, 0, 60)
    with pytest.raises(KinematicsError):
        inverse(GEOMETRY, unreachable)
    commander = held()
    commander.start(_Jump(HOME, unreachable), 0.0)
    angles, pose, time = commander.angles.copy(), commander.pose, commander.time
    cmd = commander.compute(PERIOD)
    assert not cmd.sendable and isinstance(cmd.error, KinematicsError)
    assert commander.advance(cmd) is Advance.FAILED
    assert commander.time == time and commander.pose == pose and commander.trajectory is not None
    np.testing.assert_array_equal(commander.angles, angles)


# ---------------------------------------------------------------------------------------------- active or not

def test_no_setpoint_after_release() -> None:
    commander = held()
    commander.start(plan(GEOMETRY, HOME, near_home(3, 0, 0), LIMITS), 0.0)
    commander.advance(commander.compute(PERIOD))
    commander.release()
    assert not commander.active
    try:
        cmd = commander.compute(2 * PERIOD)
    except RuntimeError:
        return
    assert not cmd.sendable


def test_no_setpoint_before_hold() -> None:
    commander = Commander(GEOMETRY, LIMITS, PERIOD)
    assert not commander.active
    try:
        cmd = commander.compute(PERIOD)
    except RuntimeError:
        return
    assert not cmd.sendable


def test_hold_and_release_toggle_active() -> None:
    commander = Commander(GEOMETRY, LIMITS, PERIOD)
    assert not commander.active
    commander.hold(HOME, *_home_joints(), 0.0)
    assert commander.active
    commander.release()
    assert not commander.active and not commander.moving


def test_release_drops_the_motion() -> None:
    """Released mid-motion (a fault), the next hold starts at rest, not on the old path."""
    commander = _moving()
    _schedule(commander)
    commander.release()
    assert not commander.moving and commander.trajectory is None and commander.scheduled is None
    assert commander.twist.is_zero()
    commander.hold(commander.pose, commander.angles, commander.joints, commander.time)
    cmd = commander.compute(commander.time + PERIOD)
    assert cmd.trajectory is None
    np.testing.assert_array_equal(cmd.angles, commander.angles)
