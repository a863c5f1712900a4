"""Numbers at the edges of a float's range, as a network client can send them: refused naming the cause, never an
arithmetic error (ZeroDivisionError, OverflowError) or a kinematics error in the planner's place; and refusal
messages that print the numbers they compare apart."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from kinematics import Geometry, Pose, UnreachablePose, format_apart, inverse
from service.core.commander import CommandBasis
from service.core.planning import PlanBasis, plan_goal
from service.model import Mode
from service.trajectory import (
    LIMIT_RANGES,
    GoalTooFast,
    InvalidGoal,
    InvalidLimits,
    MotionLimits,
    PathRefused,
    Twist,
    compose_relative,
    plan,
    stop_trajectory,
)
from tests.service.trajectory_oracles import near_home

# The longest message a refusal may have: six arms' reasons of a sentence each. A 300-digit number is past it.
_MESSAGE_MAX = 1200


@pytest.fixture(scope="module")
def geometry() -> Geometry:
    return Geometry.default()


@pytest.mark.parametrize("duration", [1e300, 1e308, 1.7e308])
def test_a_duration_near_a_floats_range_is_planned_and_sampled(geometry: Geometry, duration: float) -> None:
    goal = near_home(geometry, x=5.0)
    trajectory = plan(geometry, geometry.home, goal, MotionLimits(), duration=duration)
    assert trajectory.duration == pytest.approx(duration, rel=1e-9)
    middle = trajectory.sample(trajectory.duration / 2)
    assert np.isfinite(middle.pose.xyzrpy()).all() and not middle.done
    assert 0.0 < trajectory.path_parameter(trajectory.duration / 2) < 1.0
    assert trajectory.sample(trajectory.duration).pose.xyzrpy() == pytest.approx(goal.xyzrpy())


@pytest.mark.parametrize("key", sorted(LIMIT_RANGES))
@pytest.mark.parametrize("scale", [1e308, 1e-300])
def test_limits_beyond_their_range_are_refused_naming_the_key_and_the_range(key: str, scale: float) -> None:
    low, high = LIMIT_RANGES[key]
    with pytest.raises(InvalidLimits, match=key) as info:
        MotionLimits.from_config({key: scale})
    assert f"[{low:g}, {high:g}]" in str(info.value)
    field = {"linear_speed_mm_s": "linear_speed", "linear_accel_mm_s2": "linear_accel",
             "angular_speed_deg_s": "angular_speed", "angular_accel_deg_s2": "angular_accel",
             "drive_speed_deg_s": "drive_speed", "max_condition": "max_condition"}[key]
    with pytest.raises(InvalidLimits, match=key):
        MotionLimits(**{field: scale})


@pytest.mark.parametrize("key", sorted(LIMIT_RANGES))
def test_limits_at_either_end_of_their_range_plan(geometry: Geometry, key: str) -> None:
    for value in LIMIT_RANGES[key]:
        limits = MotionLimits.from_config({key: value})
        try:
            trajectory = plan(geometry, geometry.home, near_home(geometry, x=1.0, roll=0.5), limits)
        except (GoalTooFast, PathRefused):
            continue  # a refusal is an answer; an arithmetic error is what this test is about
        assert math.isfinite(trajectory.duration) and trajectory.duration > 0.0


@pytest.mark.parametrize("distance", [1e300, 1e305, 1e308])
def test_a_goal_near_a_floats_range_is_refused_in_a_short_message(geometry: Geometry, distance: float) -> None:
    _, hy, hz, *_ = geometry.home.xyzrpy().tolist()
    goal = Pose.from_xyzrpy(distance, hy, hz, 0.0, 0.0, 0.0)
    for duration in (None, 2.0):
        with pytest.raises((PathRefused, InvalidGoal, GoalTooFast)) as info:
            plan(geometry, geometry.home, goal, MotionLimits(), duration=duration)
        assert len(str(info.value)) < _MESSAGE_MAX, str(info.value)


def test_a_relative_delta_that_overflows_the_position_is_an_invalid_goal_naming_it() -> None:
    far = Pose.from_xyzrpy(1e308, 0.0, 0.15, 0.0, 0.0, 0.0)
    with pytest.raises(InvalidGoal, match=r"delta\.x") as info:
        compose_relative(far, [1e308, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert info.value.field == "delta.x"
    # Huge angles are only turns: an answer, finite.
    turned = compose_relative(far, [0.0, 0.0, 0.0, 1e308, 1e308, 1e308])
    assert np.isfinite(turned.xyzrpy()).all()


@pytest.mark.parametrize(("linear", "angular", "field"), [
    ((1e308, 0.0, 0.0), (0.0, 0.0, 0.0), "twist.linear"),
    ((1e200, 1e200, 0.0), (0.0, 0.0, 0.0), "twist.linear"),
    ((0.0, 0.0, 0.0), (1e308, 0.0, 0.0), "twist.angular"),
])
def test_a_stop_from_a_twist_past_a_floats_range_is_an_invalid_goal(
    geometry: Geometry, linear: tuple[float, ...], angular: tuple[float, ...], field: str
) -> None:
    with pytest.raises(InvalidGoal, match=re.escape(field)):
        stop_trajectory(geometry.home, Twist(np.array(linear), np.array(angular)), MotionLimits())


def test_a_stop_at_an_ordinary_speed_still_plans(geometry: Geometry) -> None:
    stop = stop_trajectory(geometry.home, Twist(np.array([0.05, 0.0, 0.0]), np.zeros(3)), MotionLimits())
    assert stop.duration == pytest.approx(0.05 / MotionLimits().linear_accel)


def test_format_apart_shows_the_difference_it_reports() -> None:
    for a, b in [(140.04, 140.0), (-80.00002, -80.0), (0.3, 0.3004), (1e305, 140.0), (2.5e7, 2.5000001e7)]:
        first, second = format_apart(a, b)
        assert first != second, (a, b)
        assert float(first) == pytest.approx(a, rel=1e-6) and float(second) == pytest.approx(b, rel=1e-6)
        assert len(first) < 30 and len(second) < 30
    assert format_apart(12.34, 56.78) == ("12.3", "56.8")  # no more digits than it takes


def _just_past(geometry: Geometry, axis: str, start: float, stop: float) -> UnreachablePose:
    """The refusal a hair (under 0.01 mm) past the edge of the workspace, from reachable `start` along `axis`."""
    inside, outside = start, stop
    while abs(outside - inside) > 0.005:
        middle = (inside + outside) / 2
        try:
            inverse(geometry, near_home(geometry, **{axis: middle}))
            inside = middle
        except UnreachablePose:
            outside = middle
    with pytest.raises(UnreachablePose) as info:
        inverse(geometry, near_home(geometry, **{axis: outside}))
    return info.value


def _numbers(reason: str) -> list[str]:
    inside = reason[reason.index("(") + 1:reason.rindex(")")]
    return [w.rstrip("°") for w in inside.split() if w.rstrip("°").lstrip("-").replace(".", "", 1).isdigit()]


@pytest.mark.parametrize(("axis", "stop"), [("dz", 60.0), ("dz", -60.0), ("x", 80.0)])
def test_a_refusal_just_past_the_edge_reads_two_different_numbers(
    geometry: Geometry, axis: str, stop: float
) -> None:
    # Below home the first to fail may be a drive at its -80° limit, by a thousandth of a degree.
    refusal = _just_past(geometry, axis, 0.0, stop)
    for reason in refusal.reasons:
        needed, has = _numbers(reason)
        assert needed != has, reason
        bound = 1000.0 * float(geometry.rod_length[0]) if "rod too" in reason else -80.0
        assert float(has) == pytest.approx(bound, abs=1e-9)


@pytest.mark.parametrize(("axis", "stop"), [("dz", -20.0), ("dz", 20.0), ("x", 30.0)])
def test_a_drive_limit_refusal_just_past_the_limit_reads_two_different_numbers(
    geometry: Geometry, axis: str, stop: float
) -> None:
    narrow = Geometry.from_mapping({**geometry.to_mapping(), "drive_limits": [-10.0, 10.0]})
    refusal = _just_past(narrow, axis, 0.0, stop)
    for reason in refusal.reasons:
        assert "drive limit" in reason, reason
        angle, limit = _numbers(reason)
        assert angle != limit, reason
        assert abs(float(limit)) == pytest.approx(10.0)


def test_goal_too_fast_reads_two_different_durations(geometry: Geometry) -> None:
    goal = near_home(geometry, x=10.0)
    fastest = plan(geometry, geometry.home, goal, MotionLimits()).duration
    with pytest.raises(GoalTooFast) as info:
        plan(geometry, geometry.home, goal, MotionLimits(), duration=fastest * (1 - 1e-6))
    asked, least = (w for w in str(info.value).replace("(", " ").split() if w[0].isdigit() and "." in w)
    assert asked != least, str(info.value)


def test_plan_goal_refuses_a_huge_relative_goal_as_a_trajectory_error(geometry: Geometry) -> None:
    far = Pose.from_xyzrpy(1e308, 0.0, 0.15, 0.0, 0.0, 0.0)
    command = CommandBasis(pose=geometry.home, time=0.0, trajectory=None, t0=0.0, scheduled=None,
                           limits=MotionLimits())
    planned = plan_goal(geometry, PlanBasis(1, Mode.ENABLED, far, command), far, None, True, 0.02)
    assert planned is not None and planned.trajectory is None
    assert isinstance(planned.error, InvalidGoal) and planned.error.field == "delta.x"
