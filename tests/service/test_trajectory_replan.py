"""Trajectories from a moving start: a replan keeps the commanded pose and velocity continuous and the limits,
and a stop decelerates along the current velocity within them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, Pose
from service.trajectory import GoalTooFast, PathRefused, Trajectory, Twist, plan, stop_trajectory
from tests.service.trajectory_oracles import (
    BLEND_ANGULAR_SLACK,
    DEG,
    GOALS,
    LIMITS,
    MM,
    Dense,
    assert_within_limits,
    near_home,
)


@pytest.fixture(scope="module")
def geometry() -> Geometry:
    return Geometry.default()


# ---------------------------------------------------------------------------------------------- replanning


def replan_at(geometry: Geometry, old: Trajectory, t: float, goal: Pose) -> tuple[Trajectory, Dense]:
    switch = old.sample(t)
    new = plan(geometry, switch.pose, goal, LIMITS, start_twist=switch.twist)
    first = new.sample(0.0)
    np.testing.assert_allclose(first.pose.position, switch.pose.position, atol=1e-12)
    np.testing.assert_allclose(first.pose.rotation, switch.pose.rotation, atol=1e-12)
    np.testing.assert_allclose(first.twist.linear, switch.twist.linear, atol=1e-12)
    np.testing.assert_allclose(first.twist.angular, switch.twist.angular, atol=1e-12)
    return new, Dense(new)


def test_replanning_from_a_moving_trajectory_is_continuous(geometry: Geometry) -> None:
    old = plan(geometry, near_home(geometry), near_home(geometry, **GOALS["mixed"]), LIMITS)
    goal = near_home(geometry, x=12.0, y=-10.0, dz=-6.0, roll=-4.0, pitch=6.0, yaw=-5.0)
    t_switch = 0.4 * old.duration
    new, dense = replan_at(geometry, old, t_switch, goal)
    # Stitch old (up to the switch) and new, sampled at one step: the finite-difference velocity must not
    # jump across the switch and the acceleration must stay within the limits there too.
    dt = dense.dt
    before = [old.sample(t_switch - k * dt).pose for k in (2, 1)]
    after = [new.sample(k * dt).pose for k in (0, 1, 2)]
    positions = np.stack([p.position for p in [*before, *after]])
    accel = np.diff(positions, n=2, axis=0) / dt**2
    assert np.max(np.linalg.norm(accel, axis=1)) <= LIMITS.linear_accel * (1 + 1e-3)
    assert_within_limits(dense, LIMITS, BLEND_ANGULAR_SLACK)
    assert new.sample(new.duration).pose == goal
    np.testing.assert_allclose(new.sample(new.duration * (1 - 1e-9)).pose.position, goal.position, atol=1e-9)


def test_replanning_to_the_current_pose_while_moving_comes_back(geometry: Geometry) -> None:
    old = plan(geometry, near_home(geometry), near_home(geometry, x=30.0), LIMITS)
    switch = old.sample(0.25)
    assert np.linalg.norm(switch.twist.linear) > 0.09
    new = plan(geometry, switch.pose, switch.pose, LIMITS, start_twist=switch.twist)
    assert new.duration > 0.0
    dense = Dense(new)
    assert_within_limits(dense, LIMITS)
    # Overshoot by the blend's bounded offset (|v0|·τ/3 with τ = 3|v0|/a: |v0|²/a), then back.
    overshoot = np.max(np.linalg.norm(dense.positions - switch.pose.position, axis=1))
    v0 = float(np.linalg.norm(switch.twist.linear))
    assert 0.0 < overshoot <= v0**2 / LIMITS.linear_accel * (1 + 1e-6)
    assert new.sample(new.duration).pose == switch.pose


# ---------------------------------------------------------------------------------------------- stop


def test_stop_decelerates_within_limits_along_the_velocity_and_holds(geometry: Geometry) -> None:
    moving = plan(geometry, near_home(geometry), near_home(geometry, **GOALS["mixed"]), LIMITS)
    now = moving.sample(0.5 * moving.duration)
    stop = stop_trajectory(now.pose, now.twist, LIMITS)
    first = stop.sample(0.0)
    np.testing.assert_allclose(first.twist.linear, now.twist.linear, atol=1e-12)
    np.testing.assert_allclose(first.twist.angular, now.twist.angular, atol=1e-12)
    dense = Dense(stop)
    assert_within_limits(dense, LIMITS)
    speeds = np.linalg.norm(dense.linear_velocity(), axis=1)
    assert np.all(np.diff(speeds) <= 1e-9), "a stop only slows down"
    direction = now.twist.linear / np.linalg.norm(now.twist.linear)
    travel = dense.positions - now.pose.position
    np.testing.assert_allclose(np.cross(travel, direction), 0.0, atol=1e-12)
    end = stop.sample(stop.duration + 1.0)
    assert end.done and Twist(end.twist.linear, end.twist.angular).is_zero()
    # It stops no farther than the goal of the path it was on: the plan never decelerates harder.
    remaining = np.linalg.norm(moving.goal.position - now.pose.position)
    assert np.linalg.norm(end.pose.position - now.pose.position) <= remaining


def test_stop_at_rest_is_done_at_once(geometry: Geometry) -> None:
    stop = stop_trajectory(near_home(geometry), Twist.zero(), LIMITS)
    assert stop.duration == 0.0 and stop.sample(0.0).done


# ---------------------------------------------------------------------------------------------- properties


workspace_pose = st.tuples(
    st.floats(-12.0, 12.0), st.floats(-12.0, 12.0), st.floats(143.0, 163.0),
    st.floats(-6.0, 6.0), st.floats(-6.0, 6.0), st.floats(-6.0, 6.0),
)


def mm_deg_pose(values: tuple[float, ...]) -> Pose:
    x, y, z, roll, pitch, yaw = values
    return Pose.from_xyzrpy(x * MM, y * MM, z * MM, roll * DEG, pitch * DEG, yaw * DEG)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(a=workspace_pose, b=workspace_pose, c=workspace_pose, switch=st.floats(0.05, 0.95))
# Found by a CI run: a replan whose only motion is the blend (see the test below).
@example(a=(0.0, 0.0, 143.0, 0.0, 0.0, 0.0), b=(0.0, 0.0, 143.0, 0.0, 1e-09, 0.0),
         c=(0.0, 0.0, 143.0, 0.0, 1e-09, 0.0), switch=0.40625)
def test_random_moves_and_replans_keep_limits_and_continuity(
    geometry: Geometry, a: tuple[float, ...], b: tuple[float, ...], c: tuple[float, ...], switch: float
) -> None:
    start, goal, other = mm_deg_pose(a), mm_deg_pose(b), mm_deg_pose(c)
    # The box's corners combine extremes the bench robot cannot reach or can reach only near a singularity;
    # refusing those is right (and tested elsewhere), this property is about the paths that are accepted.
    try:
        first = plan(geometry, start, goal, LIMITS)
    except PathRefused:
        assume(False)
    assert first.sample(first.duration).pose == goal
    if first.duration == 0.0:
        return
    assert_within_limits(Dense(first, dt=1e-3), LIMITS)
    try:
        second, dense = replan_at(geometry, first, switch * first.duration, other)
    except PathRefused:
        assume(False)
    assert_within_limits(dense, LIMITS, BLEND_ANGULAR_SLACK)
    assert float(dense.drive_rates(geometry).max()) <= LIMITS.drive_speed * 1.01
    assert second.sample(second.duration).pose == other


def test_a_replan_shorter_than_its_blend_still_ends_on_the_goal(geometry: Geometry) -> None:
    # Half-way down a 24 mm move at full speed, re-sent to the same goal: the fade-out of the current velocity
    # (3·|v0|/a = 0.6 s) outlasts the remaining straight-line motion; the path must wait for it, not jump.
    start, goal = near_home(geometry, dz=12.0), near_home(geometry, dz=-12.0)
    first = plan(geometry, start, goal, LIMITS)
    second, dense = replan_at(geometry, first, 0.5 * first.duration, goal)
    assert second.duration >= 3.0 * LIMITS.linear_speed / LIMITS.linear_accel * (1 - 1e-9)
    np.testing.assert_allclose(second.sample(second.duration * (1 - 1e-9)).pose.position, goal.position, atol=1e-9)
    assert_within_limits(dense, LIMITS, BLEND_ANGULAR_SLACK)
    switch = first.sample(0.5 * first.duration)
    with pytest.raises(GoalTooFast) as info:
        plan(geometry, switch.pose, goal, LIMITS, start_twist=switch.twist, duration=0.3)
    assert info.value.limit == "linear_accel_mm_s2"


def test_a_replan_whose_only_motion_is_the_blend_lasts_the_blend(geometry: Geometry) -> None:
    # A move of 1e-9° re-sent to its own goal while moving: what is left of the straight line is below rounding
    # (taken as none), so only the fade-out of the current velocity moves. That planned a trapezoid with
    # infinite caps and divided by zero; it must give a path that lasts the blend and ends on the goal.
    start, goal = mm_deg_pose((0.0, 0.0, 143.0, 0.0, 0.0, 0.0)), mm_deg_pose((0.0, 0.0, 143.0, 0.0, 1e-9, 0.0))
    first = plan(geometry, start, goal, LIMITS)
    second, dense = replan_at(geometry, first, 0.4 * first.duration, goal)
    switch = first.sample(0.4 * first.duration)
    blend = 3.0 * float(np.linalg.norm(switch.twist.angular)) / LIMITS.angular_accel
    assert second.duration == pytest.approx(blend, rel=1e-9)
    assert second.sample(second.duration).pose == goal
    np.testing.assert_allclose(second.sample(second.duration * (1 - 1e-9)).pose.rotation, goal.rotation, atol=1e-12)
    assert_within_limits(dense, LIMITS, BLEND_ANGULAR_SLACK)
    stretched = plan(geometry, switch.pose, goal, LIMITS, start_twist=switch.twist, duration=2.0 * blend)
    assert stretched.duration == pytest.approx(2.0 * blend, rel=1e-12)
