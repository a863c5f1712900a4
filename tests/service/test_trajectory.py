"""Trajectories planned from rest: limits, arrival, slerp, stretching, refusals and the whole-path IK check.

The oracles are independent of the code under test: speeds and accelerations come from finite differences
of densely sampled poses, rotations are compared through scipy (`Rotation`, `Slerp`), drive rates from
`kinematics.inverse_batch` on the sampled poses (see `tests.service.trajectory_oracles`), and expected
durations from the trapezoid written out by hand in each test. Limits, goals from outside and replanning
have files of their own (``test_trajectory_*.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

import service.trajectory.planner
from kinematics import Geometry, Pose, condition_number, inverse, inverse_displaced_conditioned
from service.trajectory import GoalTooFast, MotionLimits, PathRefused, Twist, plan
from tests.service.trajectory_oracles import DEG, GOALS, LIMITS, Dense, assert_within_limits, near_home


@pytest.fixture(scope="module")
def geometry() -> Geometry:
    return Geometry.default()


# ---------------------------------------------------------------------------------------------- shape of the path


@pytest.mark.parametrize("name", sorted(GOALS))
def test_profile_respects_every_limit_and_reaches_one(geometry: Geometry, name: str) -> None:
    start = near_home(geometry)
    trajectory = plan(geometry, start, near_home(geometry, **GOALS[name]), LIMITS)
    dense = Dense(trajectory)
    assert_within_limits(dense, LIMITS)
    # Time-optimal within the limits: some limit is reached (to the resolution of the finite differences).
    lin_v, ang_v = dense.max_speed()
    lin_a, ang_a = dense.max_accel()
    ratios = [lin_v / LIMITS.linear_speed, ang_v / LIMITS.angular_speed,
              lin_a / LIMITS.linear_accel, ang_a / LIMITS.angular_accel,
              float(dense.drive_rates(geometry).max()) / LIMITS.drive_speed]
    assert max(ratios) > 0.97, ratios


def test_long_translation_takes_the_trapezoid_time(geometry: Geometry) -> None:
    # 30 mm at 100 mm/s and 500 mm/s²: 0.2 s each to speed up and slow down covering 10 mm each, 10 mm cruise
    # at 100 mm/s: 0.5 s in all (the drives stay under 300°/s along x).
    trajectory = plan(geometry, near_home(geometry), near_home(geometry, x=30.0), LIMITS)
    assert trajectory.duration == pytest.approx(0.5, rel=1e-9)


def test_arrives_exactly_at_the_goal_and_holds(geometry: Geometry) -> None:
    start, goal = near_home(geometry), near_home(geometry, **GOALS["mixed"])
    trajectory = plan(geometry, start, goal, LIMITS)
    assert trajectory.start == start and trajectory.goal == goal
    for t in (trajectory.duration, trajectory.duration + 10.0):
        end = trajectory.sample(t)
        assert end.done and end.pose == goal
        assert not np.any(end.twist.linear) and not np.any(end.twist.angular)
    just_before = trajectory.sample(trajectory.duration * (1 - 1e-9))
    assert not just_before.done
    np.testing.assert_allclose(just_before.pose.position, goal.position, atol=1e-9)
    np.testing.assert_allclose(just_before.pose.rotation, goal.rotation, atol=1e-9)
    first = trajectory.sample(-1.0)
    assert not first.done
    np.testing.assert_allclose(first.pose.position, start.position, atol=1e-15)
    np.testing.assert_allclose(first.pose.rotation, start.rotation, atol=1e-15)


def test_orientation_is_the_slerp_and_position_keeps_pace(geometry: Geometry) -> None:
    start, goal = near_home(geometry), near_home(geometry, **GOALS["mixed"])
    dense = Dense(plan(geometry, start, goal, LIMITS), dt=2e-3)
    fraction = np.linalg.norm(dense.positions - start.position, axis=1) / np.linalg.norm(
        goal.position - start.position)
    assert np.all(np.diff(fraction) >= -1e-12), "the position goes back"
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([start.rotation, goal.rotation])))
    expected = slerp(np.clip(fraction, 0.0, 1.0)).as_matrix()
    # Orientation at every instant is the slerp at the fraction of the line covered: the two share one
    # path parameter, so they arrive together.
    np.testing.assert_allclose(dense.rotations, expected, atol=1e-9)
    axis = (Rotation.from_matrix(goal.rotation @ start.rotation.T)).as_rotvec()
    axis /= np.linalg.norm(axis)
    omega = dense.angular_velocity()
    moving = np.linalg.norm(omega, axis=1) > 1e-6
    np.testing.assert_allclose(omega[moving] / np.linalg.norm(omega[moving], axis=1)[:, None],
                               np.broadcast_to(axis, omega[moving].shape), atol=1e-6)
    # Neither finishes early.
    late = dense.samples[int(0.99 * (len(dense.samples) - 1))].pose
    assert np.linalg.norm(late.position - goal.position) > 1e-7
    assert Rotation.from_matrix(late.rotation @ goal.rotation.T).magnitude() > 1e-7


def test_twist_is_the_derivative_of_the_pose(geometry: Geometry) -> None:
    dense = Dense(plan(geometry, near_home(geometry), near_home(geometry, **GOALS["mixed"]), LIMITS), dt=1e-4)
    mid_lin = 0.5 * (dense.twist_linear[1:] + dense.twist_linear[:-1])
    mid_ang = 0.5 * (dense.twist_angular[1:] + dense.twist_angular[:-1])
    np.testing.assert_allclose(dense.linear_velocity(), mid_lin, atol=LIMITS.linear_accel * dense.dt)
    np.testing.assert_allclose(dense.angular_velocity(), mid_ang, atol=LIMITS.angular_accel * dense.dt)


def test_goal_equal_to_start_is_done_at_once(geometry: Geometry) -> None:
    home = near_home(geometry)
    trajectory = plan(geometry, home, home, LIMITS)
    assert trajectory.duration == 0.0
    first = trajectory.sample(0.0)
    assert first.done and first.pose == home and Twist(first.twist.linear, first.twist.angular).is_zero()


@pytest.mark.parametrize("duration", [1e-4, 0.0009, 1.0])
def test_goal_equal_to_start_holds_the_duration_asked_for(geometry: Geometry, duration: float) -> None:
    """A goal the robot already holds, with a duration: it is honoured (the answer says that long, and the goal
    ends then), the start held throughout."""
    home = near_home(geometry)
    trajectory = plan(geometry, home, home, LIMITS, duration=duration)
    assert trajectory.duration == duration
    for t in (0.0, duration / 2):
        sample = trajectory.sample(t)
        assert not sample.done and sample.pose.xyzrpy() == pytest.approx(home.xyzrpy(), abs=1e-15)
        assert Twist(sample.twist.linear, sample.twist.angular).is_zero()
    assert trajectory.sample(duration).done and trajectory.sample(duration).pose == home


# ---------------------------------------------------------------------------------------------- durations


def test_a_very_long_duration_is_checked_at_a_bounded_number_of_samples(
    geometry: Geometry, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A duration of days (say, from the network) must not ask for gigabytes of samples: the check is capped and
    # spreads its samples evenly, still end to end. A path through an unreachable pose is still refused.
    counts: list[int] = []
    check = inverse_displaced_conditioned

    def counting(*args: Any, **kwargs: Any) -> Any:
        counts.append(len(args[2]))
        return check(*args, **kwargs)

    monkeypatch.setattr(service.trajectory.planner, "inverse_displaced_conditioned", counting)
    goal = near_home(geometry, x=10.0, yaw=5.0)
    week = 7 * 24 * 3600.0
    trajectory = plan(geometry, geometry.home, goal, LIMITS, duration=week)
    assert trajectory.duration == pytest.approx(week)
    assert counts == [service.trajectory.planner._MAX_CHECK_SAMPLES + 1]
    assert trajectory.sample(week).pose == goal
    with pytest.raises(PathRefused):
        plan(geometry, geometry.home, near_home(geometry, yaw=60.0), LIMITS, duration=week)


def test_duration_stretches_the_motion(geometry: Geometry) -> None:
    start, goal = near_home(geometry), near_home(geometry, **GOALS["mixed"])
    fastest = plan(geometry, start, goal, LIMITS).duration
    slow = plan(geometry, start, goal, LIMITS, duration=2.5 * fastest)
    assert slow.duration == pytest.approx(2.5 * fastest, rel=1e-9)
    dense = Dense(slow)
    assert_within_limits(dense, LIMITS)
    assert slow.sample(slow.duration).pose == goal
    assert not slow.sample(0.99 * slow.duration).done


@pytest.mark.parametrize(("goal", "duration", "limit"), [
    # 30 mm: at least 0.5 s (see above). A triangle at 500 mm/s² needs 2·sqrt(30 mm / 500 mm/s²) = 0.49 s,
    # so 0.495 s is feasible for the acceleration and too fast only for the speed; 0.3 s is too fast for both.
    (dict(x=30.0), 0.495, "linear_speed_mm_s"),
    (dict(x=30.0), 0.3, "linear_accel_mm_s2"),
    # 8° at 450°/s² as a triangle: 2·sqrt(8/450) = 0.267 s, peaking at 60°/s < 90°/s.
    (dict(yaw=8.0), 0.2, "angular_accel_deg_s2"),
])
def test_too_short_a_duration_is_refused_naming_the_limit(
    geometry: Geometry, goal: dict[str, float], duration: float, limit: str
) -> None:
    with pytest.raises(GoalTooFast) as info:
        plan(geometry, near_home(geometry), near_home(geometry, **goal), LIMITS, duration=duration)
    assert info.value.limit == limit
    assert limit in str(info.value)
    assert info.value.requested == duration


def test_yaw_triangle_duration_is_feasible_just_above_its_minimum(geometry: Geometry) -> None:
    minimum = 2 * math.sqrt(8.0 / 450.0)
    trajectory = plan(geometry, near_home(geometry), near_home(geometry, yaw=8.0), LIMITS)
    assert trajectory.duration == pytest.approx(minimum, rel=1e-9)
    plan(geometry, near_home(geometry), near_home(geometry, yaw=8.0), LIMITS, duration=minimum * 1.001)


def test_drive_speed_limit_stretches_the_profile(geometry: Geometry) -> None:
    slow_drives = MotionLimits(drive_speed=20 * DEG)
    start, goal = near_home(geometry), near_home(geometry, x=10.0, dz=10.0, pitch=5.0)
    cartesian = plan(geometry, start, goal, LIMITS)
    stretched = plan(geometry, start, goal, slow_drives)
    assert stretched.duration > 1.5 * cartesian.duration
    rates = Dense(stretched).drive_rates(geometry)
    assert rates.max() <= slow_drives.drive_speed * 1.01
    assert rates.max() >= slow_drives.drive_speed * 0.9, "the drive limit should bind"
    assert_within_limits(Dense(stretched), slow_drives)
    with pytest.raises(GoalTooFast) as info:
        plan(geometry, start, goal, slow_drives, duration=cartesian.duration * 1.1)
    assert info.value.limit == "drive_speed_deg_s"


# ---------------------------------------------------------------------------------------------- refusals


def test_unreachable_goal_far_away_is_refused(geometry: Geometry) -> None:
    with pytest.raises(PathRefused) as info:
        plan(geometry, near_home(geometry), near_home(geometry, x=200.0), LIMITS)
    refusal = info.value
    assert refusal.error == "unreachable"
    assert refusal.arms and all(0 <= arm < 6 for arm in refusal.arms)
    assert len(refusal.reasons) == len(refusal.arms)
    assert all(f"arm {arm}" in reason for arm, reason in zip(refusal.arms, refusal.reasons, strict=True))
    assert 0.0 < refusal.at < 1.0
    # The reported fraction is where reach is lost: just before it the path is reachable, at it it is not.
    line = near_home(geometry).position, near_home(geometry, x=200.0).position
    at_point = line[0] + refusal.at * (line[1] - line[0])
    before = line[0] + (refusal.at - 0.01) * (line[1] - line[0])
    home_rpy = geometry.home.xyzrpy()[3:].tolist()
    inverse(geometry, Pose.from_xyzrpy(*before.tolist(), *home_rpy))
    with pytest.raises(ValueError):
        inverse(geometry, Pose.from_xyzrpy(*at_point.tolist(), *home_rpy))
    assert refusal.detail() == {"error": "unreachable", "arms": list(refusal.arms),
                                "reasons": list(refusal.reasons), "at": refusal.at}


def test_near_singular_path_is_refused(geometry: Geometry) -> None:
    start, goal = near_home(geometry), near_home(geometry, dz=-10.0, roll=8.0, pitch=-8.0)
    at_start, at_goal = condition_number(geometry, start), condition_number(geometry, goal)
    assert at_goal != at_start
    bound = 0.5 * (at_start + at_goal)
    low, high = (start, goal) if at_start < at_goal else (goal, start)
    with pytest.raises(PathRefused) as info:
        plan(geometry, low, high, MotionLimits(max_condition=bound))
    assert info.value.error == "singular"
    assert 0.0 < info.value.at <= 1.0
    assert f"{bound:.4g}" in info.value.reasons[0]


# ---------------------------------------------------------------------------------------------- path check


@pytest.mark.parametrize("blended", [False, True], ids=["at-rest", "replanned"])
def test_vectorised_path_sampling_is_what_sample_gives(geometry: Geometry, blended: bool) -> None:
    # plan() checks the path from a vectorised sampler; it must check the poses sample() will command.
    goal = near_home(geometry, x=12.0, y=-8.0, dz=5.0, roll=4.0, yaw=-6.0)
    trajectory = plan(geometry, geometry.home, goal, LIMITS)
    if blended:
        switch = trajectory.sample(0.4 * trajectory.duration)
        trajectory = plan(geometry, switch.pose, near_home(geometry, x=-6.0, pitch=3.0), LIMITS,
                          start_twist=switch.twist)
    times = np.linspace(0.0, trajectory.duration, 97)
    translations, rotvecs, s = trajectory._moves(times)
    xyzrpy = inverse_displaced_conditioned(geometry, trajectory.start, translations, rotvecs, 100.0)[0]
    for t, row, s_t in zip(times, xyzrpy, s, strict=True):
        pose = trajectory.sample(float(t)).pose
        np.testing.assert_allclose(row[:3], pose.position, atol=1e-15)
        np.testing.assert_allclose(Rotation.from_euler("xyz", row[3:]).as_matrix(), pose.rotation, atol=1e-14)
        assert s_t == pytest.approx(trajectory.path_parameter(float(t)), abs=1e-15)


def test_singular_refusal_reports_the_first_sample_above_the_bound(geometry: Geometry) -> None:
    # Along a yaw turn the condition number rises monotonically; the refusal must name where it first passes.
    start, goal = near_home(geometry, yaw=20.0), near_home(geometry, yaw=39.0)
    bound = 0.5 * (condition_number(geometry, start) + condition_number(geometry, goal))
    with pytest.raises(PathRefused) as info:
        plan(geometry, start, goal, MotionLimits(max_condition=bound))
    assert info.value.error == "singular" and info.value.arms == ()
    # Bisect the path parameter independently, on single poses, for where the bound is crossed.
    rotation = Rotation.from_matrix(goal.rotation @ start.rotation.T).as_rotvec()

    def cond_at(s: float) -> float:
        r = Rotation.from_rotvec(s * rotation).as_matrix() @ start.rotation
        position = start.position + s * (goal.position - start.position)
        return condition_number(geometry, Pose.from_rotation_matrix(position, r))

    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cond_at(mid) <= bound else (lo, mid)
    # The check samples every 5 ms, so it sees the crossing at most one sample late.
    assert hi <= info.value.at <= hi + 0.05
    assert float(info.value.reasons[0].split()[2]) > bound
