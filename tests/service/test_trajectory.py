"""Trajectories: limits, arrival, slerp, stretching, replanning continuity and the whole-path IK check.

The oracles are independent of the code under test: speeds and accelerations come from finite differences
of densely sampled poses, rotations are compared through scipy (`Rotation`, `Slerp`), drive rates from
`kinematics.inverse_batch` on the sampled poses, and expected durations from the trapezoid written out by
hand in each test.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from kinematics import Geometry, Pose, condition_number, inverse, inverse_batch, inverse_displaced_conditioned
from service.trajectory import (
    GoalTooFast,
    InvalidGoal,
    InvalidLimits,
    MotionLimits,
    PathRefused,
    Trajectory,
    TrajectoryError,
    Twist,
    compose_relative,
    plan,
    pose_from_xyzrpy,
    stop_trajectory,
)

MM = 1e-3
DEG = math.pi / 180.0
LIMITS = MotionLimits()
# Second differences average the acceleration over two steps, so they never exceed its true bound; the
# slack is for rounding only. The blended orientation has a documented second-order excess.
SLACK = 1e-6
BLEND_ANGULAR_SLACK = 0.05


@pytest.fixture(scope="module")
def geometry() -> Geometry:
    return Geometry.default()


def near_home(geometry: Geometry, x: float = 0.0, y: float = 0.0, dz: float = 0.0,
              roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> Pose:
    """A pose given as an offset from home, millimetres and degrees."""
    hx, hy, hz, hr, hp, hw = geometry.home.xyzrpy().tolist()
    return Pose.from_xyzrpy(hx + x * MM, hy + y * MM, hz + dz * MM, hr + roll * DEG, hp + pitch * DEG,
                            hw + yaw * DEG)


class Dense:
    """A trajectory sampled every ``dt`` seconds, with finite-difference rates computed from the poses."""

    def __init__(self, trajectory: Trajectory, dt: float = 5e-4) -> None:
        count = max(math.ceil(trajectory.duration / dt), 1)
        self.times = np.linspace(0.0, trajectory.duration, count + 1)
        self.dt = float(self.times[1] - self.times[0]) if count else 0.0
        samples = [trajectory.sample(float(t)) for t in self.times]
        self.samples = samples
        self.positions = np.stack([s.pose.position for s in samples])
        self.rotations = np.stack([s.pose.rotation for s in samples])
        self.twist_linear = np.stack([s.twist.linear for s in samples])
        self.twist_angular = np.stack([s.twist.angular for s in samples])

    def linear_velocity(self) -> NDArray[np.float64]:
        v: NDArray[np.float64] = np.diff(self.positions, axis=0) / self.dt
        return v

    def angular_velocity(self) -> NDArray[np.float64]:
        # R[k+1] = Exp(ω·dt)·R[k] for base-frame ω.
        step = Rotation.from_matrix(self.rotations[1:] @ np.transpose(self.rotations[:-1], (0, 2, 1)))
        w: NDArray[np.float64] = step.as_rotvec() / self.dt
        return w

    def max_speed(self) -> tuple[float, float]:
        return (float(np.max(np.linalg.norm(self.linear_velocity(), axis=1))),
                float(np.max(np.linalg.norm(self.angular_velocity(), axis=1))))

    def max_accel(self) -> tuple[float, float]:
        lin = np.diff(self.linear_velocity(), axis=0) / self.dt
        ang = np.diff(self.angular_velocity(), axis=0) / self.dt
        # A move shorter than two steps has no second difference: nothing to bound (initial=0).
        return (float(np.max(np.linalg.norm(lin, axis=1), initial=0.0)),
                float(np.max(np.linalg.norm(ang, axis=1), initial=0.0)))

    def drive_rates(self, geometry: Geometry) -> NDArray[np.float64]:
        joints, reachable = inverse_batch(geometry, np.stack([s.pose.xyzrpy() for s in self.samples]))
        assert reachable.all()
        rates: NDArray[np.float64] = np.abs(np.diff(joints[:, :, 0], axis=0)) / self.dt
        return rates


def assert_within_limits(dense: Dense, limits: MotionLimits, angular_accel_slack: float = SLACK) -> None:
    lin_v, ang_v = dense.max_speed()
    lin_a, ang_a = dense.max_accel()
    assert lin_v <= limits.linear_speed * (1 + SLACK), f"linear speed {lin_v / MM:.3f} mm/s"
    assert ang_v <= limits.angular_speed * (1 + SLACK), f"angular speed {ang_v / DEG:.3f} deg/s"
    assert lin_a <= limits.linear_accel * (1 + SLACK), f"linear accel {lin_a / MM:.3f} mm/s²"
    assert ang_a <= limits.angular_accel * (1 + angular_accel_slack), f"angular accel {ang_a / DEG:.3f} deg/s²"


# ---------------------------------------------------------------------------------------------- limits


def test_limits_from_config_converts_to_si() -> None:
    limits = MotionLimits.from_config({
        "linear_speed_mm_s": 50, "linear_accel_mm_s2": 250.0, "angular_speed_deg_s": 45,
        "angular_accel_deg_s2": 180, "drive_speed_deg_s": 120, "max_condition": 200,
    })
    assert limits.linear_speed == pytest.approx(0.050)
    assert limits.linear_accel == pytest.approx(0.250)
    assert limits.angular_speed == pytest.approx(math.pi / 4)
    assert limits.angular_accel == pytest.approx(math.pi)
    assert limits.drive_speed == pytest.approx(2 * math.pi / 3)
    assert limits.max_condition == 200


def test_limits_defaults_are_the_bench_robots() -> None:
    assert MotionLimits.from_config({}) == MotionLimits()
    assert MotionLimits().to_config() == pytest.approx({
        "linear_speed_mm_s": 100.0, "linear_accel_mm_s2": 500.0, "angular_speed_deg_s": 90.0,
        "angular_accel_deg_s2": 450.0, "drive_speed_deg_s": 300.0, "max_condition": LIMITS.max_condition,
    })


@pytest.mark.parametrize("value", [0, -5.0, math.nan, math.inf, "fast", True, None])
@pytest.mark.parametrize("key", ["linear_speed_mm_s", "angular_accel_deg_s2", "max_condition"])
def test_limits_from_config_refuses_bad_values_naming_the_key(key: str, value: object) -> None:
    with pytest.raises(InvalidLimits, match=key) as info:
        MotionLimits.from_config({key: value})
    assert info.value.key == key
    assert isinstance(info.value, TrajectoryError) and isinstance(info.value, ValueError)


def test_limits_from_config_refuses_unknown_key() -> None:
    with pytest.raises(InvalidLimits, match="linear_speed_m_s"):
        MotionLimits.from_config({"linear_speed_m_s": 0.1})


# ---------------------------------------------------------------------------------------------- shape of the path


GOALS = {
    "long_x": dict(x=30.0),  # cruises at the linear speed limit
    "short_diagonal": dict(x=3.0, y=-2.0, dz=1.0),  # never reaches cruise: triangle
    "yaw": dict(yaw=8.0),
    "mixed": dict(x=-10.0, y=12.0, dz=2.0, roll=5.0, pitch=-6.0, yaw=7.0),
}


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


# ---------------------------------------------------------------------------------------------- durations


def test_a_very_long_duration_is_checked_at_a_bounded_number_of_samples(
    geometry: Geometry, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A duration of days (say, from the network) must not ask for gigabytes of samples: the check is capped and
    # spreads its samples evenly, still end to end. A path through an unreachable pose is still refused.
    import service.trajectory

    counts: list[int] = []
    check = service.trajectory.inverse_displaced_conditioned

    def counting(*args: Any, **kwargs: Any) -> Any:
        counts.append(len(args[2]))
        return check(*args, **kwargs)

    monkeypatch.setattr(service.trajectory, "inverse_displaced_conditioned", counting)
    goal = near_home(geometry, x=10.0, yaw=5.0)
    week = 7 * 24 * 3600.0
    trajectory = plan(geometry, geometry.home, goal, LIMITS, duration=week)
    assert trajectory.duration == pytest.approx(week)
    assert counts == [service.trajectory._MAX_CHECK_SAMPLES + 1]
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


def test_invalid_numbers_are_refused_naming_the_field(geometry: Geometry) -> None:
    home = near_home(geometry)
    with pytest.raises(InvalidGoal, match=r"goal\.pitch"):
        pose_from_xyzrpy([0.0, 0.0, 0.15, 0.0, math.nan, 0.0])
    with pytest.raises(InvalidGoal, match=r"goal\.x"):
        pose_from_xyzrpy([math.inf, 0.0, 0.15, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidGoal, match="goal"):
        pose_from_xyzrpy([0.0, 0.0, 0.15])
    bad_twist = Twist(np.array([0.0, math.nan, 0.0]), np.zeros(3))
    with pytest.raises(InvalidGoal, match=r"start_twist\.linear\.y"):
        plan(geometry, home, home, LIMITS, start_twist=bad_twist)
    for duration in (0.0, -1.0, math.nan):
        with pytest.raises(InvalidGoal, match="duration"):
            plan(geometry, home, near_home(geometry, x=1.0), LIMITS, duration=duration)


# ---------------------------------------------------------------------------------------------- stop, relative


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


def test_compose_relative_adds_translation_and_turns_about_base_axes(geometry: Geometry) -> None:
    current = near_home(geometry, x=5.0, roll=6.0, pitch=-3.0, yaw=20.0)
    delta = [0.002, -0.001, 0.003, 0.0, 0.0, math.radians(10.0)]
    result = compose_relative(current, delta)
    np.testing.assert_allclose(result.position, current.position + np.array(delta[:3]), atol=1e-15)
    # A yaw delta about the fixed base z axis: the yaw grows by 10°, roll and pitch unchanged.
    np.testing.assert_allclose(result.xyzrpy()[3:], current.xyzrpy()[3:] + np.array([0.0, 0.0, math.radians(10.0)]),
                               atol=1e-12)
    tilt = compose_relative(current, [0.0, 0.0, 0.0, math.radians(4.0), math.radians(-2.0), 0.0])
    expected = Rotation.from_euler("xyz", [4.0, -2.0, 0.0], degrees=True) * Rotation.from_matrix(current.rotation)
    np.testing.assert_allclose(tilt.rotation, expected.as_matrix(), atol=1e-12)
    assert compose_relative(current, np.zeros(6)) == current or np.allclose(
        compose_relative(current, np.zeros(6)).xyzrpy(), current.xyzrpy(), atol=1e-15)
    with pytest.raises(InvalidGoal, match=r"delta\.roll"):
        compose_relative(current, [0, 0, 0, math.nan, 0, 0])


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
