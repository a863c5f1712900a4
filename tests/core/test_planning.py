"""Goal planning from a published basis (`plan_goal`) and the lead of a replacement's switch (`SwitchLead`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, Pose, inverse
from service.core.commander import Advance, Commander
from service.core.planning import PlanBasis, Planned, SwitchLead, plan_goal
from service.model import Mode
from service.trajectory import (
    GoalTooFast,
    InvalidGoal,
    MotionLimits,
    PathRefused,
    Trajectory,
    TrajectoryError,
    compose_relative,
    plan,
)

PERIOD = 0.002
LIMITS = MotionLimits()
GEOMETRY = Geometry.default()
HOME = GEOMETRY.home
PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.too_slow])


def near_home(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
              yaw: float = 0.0) -> Pose:
    """Home displaced by mm and degrees."""
    x, y, z = HOME.position.tolist()
    return Pose.from_xyzrpy(x + dx * 1e-3, y + dy * 1e-3, z + dz * 1e-3, math.radians(roll), math.radians(pitch),
                            math.radians(yaw))


def held() -> Commander:
    commander = Commander(GEOMETRY, LIMITS, PERIOD)
    ik = inverse(GEOMETRY, HOME)
    commander.hold(HOME, ik.drive_angles, ik.joints, 1.0)
    return commander


def moving(goal: Pose, ticks: int) -> Commander:
    """A commander `ticks` into a planned move from home to `goal`."""
    commander = held()
    commander.start(plan(GEOMETRY, HOME, goal, LIMITS), commander.time)
    for _ in range(ticks):
        commander.advance(commander.compute(commander.time + PERIOD))
    return commander


GENERATION = 7  # whatever the core's decider gives: a plan carries it back


def basis(commander: Commander, mode: Mode = Mode.ENABLED, goal: Pose | None = None) -> PlanBasis:
    return PlanBasis(GENERATION, mode, goal, commander.basis())


def accepted(planned: Planned | None) -> Trajectory:
    assert planned is not None and planned.error is None and planned.trajectory is not None
    return planned.trajectory


def assert_same_motion(new: Trajectory, old: Trajectory, t_old: float) -> None:
    """`new` starts where `old` is at `t_old`, at the same velocity."""
    a, b = new.sample(0.0), old.sample(t_old)
    np.testing.assert_allclose(a.pose.position, b.pose.position, atol=1e-12)
    np.testing.assert_allclose(a.pose.rotation, b.pose.rotation, atol=1e-12)
    np.testing.assert_allclose(a.twist.linear, b.twist.linear, atol=1e-12)
    np.testing.assert_allclose(a.twist.angular, b.twist.angular, atol=1e-12)


# ---------------------------------------------------------------------------------------------- plan_goal

def test_from_rest_starts_at_the_basis_pose() -> None:
    commander = held()
    goal = near_home(4, -2, 3, 1, 0, -1)
    planned = plan_goal(GEOMETRY, basis(commander), goal, None, False, 0.02)
    trajectory = accepted(planned)
    assert planned is not None
    assert planned.switch_at is None and planned.target == goal and trajectory.goal == goal
    assert trajectory.start == commander.pose and trajectory.sample(0.0).twist.is_zero()
    assert planned.generation == GENERATION and planned.basis_time == commander.time
    assert planned.seconds >= 0.0


def test_a_duration_is_kept() -> None:
    trajectory = accepted(plan_goal(GEOMETRY, basis(held()), near_home(2, 0, 0), 1.5, False, 0.02))
    assert trajectory.duration == pytest.approx(1.5)


@pytest.mark.parametrize("mode", [Mode.DISCONNECTED, Mode.DISABLED, Mode.FAULT])
def test_none_when_not_enabled(mode: Mode) -> None:
    assert plan_goal(GEOMETRY, basis(held(), mode), near_home(2, 0, 0), None, False, 0.02) is None


@pytest.mark.parametrize("mode", [Mode.ENABLED, Mode.MOVING])
def test_planned_when_enabled(mode: Mode) -> None:
    accepted(plan_goal(GEOMETRY, basis(held(), mode), near_home(2, 0, 0), None, False, 0.02))


_MM = st.floats(-6.0, 6.0, allow_nan=False)
_DEG = st.floats(-3.0, 3.0, allow_nan=False)
GOALS = st.builds(near_home, _MM, _MM, _MM, _DEG, _DEG, _DEG)


@PROPERTY
@given(first=GOALS, second=GOALS, ticks=st.integers(1, 60), lead_ticks=st.integers(1, 12))
def test_while_moving_the_plan_takes_over_continuously(first: Pose, second: Pose, ticks: int,
                                                       lead_ticks: int) -> None:
    """The replacement starts at the old trajectory's sample at the switch time, pose and velocity; installed,
    the commanded pose runs on across the switch without a jump and arrives at the new goal."""
    try:
        commander = moving(first, ticks)
    except TrajectoryError:
        return
    old = commander.trajectory
    if old is None:  # already there
        return
    lead = lead_ticks * PERIOD
    planned = plan_goal(GEOMETRY, basis(commander, Mode.MOVING, first), second, None, False, lead)
    assert planned is not None
    if planned.error is not None:
        return
    new = accepted(planned)
    assert planned.switch_at == commander.time + lead
    assert_same_motion(new, old, planned.switch_at - commander.t0)
    commander.schedule(new, planned.switch_at)
    speed = LIMITS.linear_speed * PERIOD * 1.01
    previous = commander.pose.position
    for _ in range(5000):
        outcome = commander.advance(commander.compute(commander.time + PERIOD))
        assert float(np.linalg.norm(commander.pose.position - previous)) <= speed
        previous = commander.pose.position
        if outcome is Advance.ARRIVED:
            break
    assert commander.pose == second


def test_a_scheduled_replacement_is_the_one_replaced() -> None:
    """A goal planned while another replacement waits for its switch starts from that one, at its switch time
    at the earliest (never from the path it is about to replace)."""
    commander = moving(near_home(5, 0, 0), 20)
    assert commander.trajectory is not None
    switch_at = commander.time + 10 * PERIOD
    sample = commander.trajectory.sample(switch_at - commander.t0)
    pending = plan(GEOMETRY, sample.pose, near_home(0, 5, 0), LIMITS, start_twist=sample.twist)
    commander.schedule(pending, switch_at)

    soon = plan_goal(GEOMETRY, basis(commander, Mode.MOVING), near_home(-3, 0, 2), None, False, 2 * PERIOD)
    assert soon is not None and soon.switch_at == switch_at
    assert_same_motion(accepted(soon), pending, 0.0)

    later = plan_goal(GEOMETRY, basis(commander, Mode.MOVING), near_home(-3, 0, 2), None, False, 30 * PERIOD)
    assert later is not None and later.switch_at == commander.time + 30 * PERIOD
    assert_same_motion(accepted(later), pending, later.switch_at - switch_at)


def test_relative_goals_compose_with_the_goal_in_force() -> None:
    goal_in_force = near_home(5, 0, 0, 0, 2, 0)
    commander = moving(goal_in_force, 15)  # the commanded pose is on its way, not at the goal
    delta = Pose.from_xyzrpy(  # a Pose whose xyzrpy is the delta: 1 mm up, 1° of yaw
        0.0, 0.0, 1e-3, 0.0, 0.0, math.radians(1.0))
    planned = plan_goal(GEOMETRY, basis(commander, Mode.MOVING, goal_in_force), delta, None, True, 0.02)
    assert planned is not None and planned.error is None
    expected = compose_relative(goal_in_force, delta.xyzrpy())
    np.testing.assert_allclose(planned.target.position, expected.position, atol=1e-15)
    np.testing.assert_allclose(planned.target.rotation, expected.rotation, atol=1e-15)
    assert float(np.linalg.norm(planned.target.position - commander.pose.position)) > 1e-3


def test_relative_goals_without_a_goal_compose_with_the_commanded_pose() -> None:
    commander = held()
    delta = Pose.from_xyzrpy(2e-3, 0.0, 0.0, 0.0, math.radians(1.0), 0.0)
    planned = plan_goal(GEOMETRY, basis(commander), delta, None, True, 0.02)
    assert planned is not None and planned.error is None
    expected = compose_relative(commander.pose, delta.xyzrpy())
    np.testing.assert_allclose(planned.target.position, expected.position, atol=1e-15)
    np.testing.assert_allclose(planned.target.rotation, expected.rotation, atol=1e-15)


@pytest.mark.parametrize(("pose", "duration", "relative", "kind"), [
    pytest.param(near_home(0, 0, 60), None, False, PathRefused, id="unreachable"),
    pytest.param(Pose.from_xyzrpy(0.0, 0.0, 0.06, 0.0, 0.0, 0.0), None, True, PathRefused, id="relative, unreachable"),
    pytest.param(near_home(20, 0, 0), 1e-3, False, GoalTooFast, id="too fast"),
    pytest.param(near_home(2, 0, 0), -1.0, False, InvalidGoal, id="negative duration"),
])
def test_refusals_come_back_in_the_result(pose: Pose, duration: float | None, relative: bool,
                                         kind: type[TrajectoryError]) -> None:
    commander = held()
    planned = plan_goal(GEOMETRY, basis(commander), pose, duration, relative, 0.02)
    assert planned is not None and planned.trajectory is None
    assert isinstance(planned.error, kind)
    assert planned.generation == GENERATION
    expected = compose_relative(commander.pose, pose.xyzrpy()) if relative else pose
    np.testing.assert_allclose(planned.target.position, expected.position, atol=1e-15)


# ---------------------------------------------------------------------------------------------- SwitchLead

def test_lead_starts_at_20_ms() -> None:
    lead = SwitchLead(PERIOD)
    assert lead.seconds == 0.02 and lead.ages == ()


def test_lead_is_a_period_past_the_oldest_recent_age() -> None:
    lead = SwitchLead(PERIOD)
    lead.record(0.010, late=False)
    assert lead.seconds == pytest.approx(0.012)
    lead.record(0.003, late=False)
    assert lead.seconds == pytest.approx(0.012)  # the oldest of the recent ages, not the last


def test_lead_is_at_least_two_periods() -> None:
    lead = SwitchLead(PERIOD)
    lead.record(0.0005, late=False)
    assert lead.seconds == pytest.approx(2 * PERIOD)


def test_lead_forgets_after_eight() -> None:
    lead = SwitchLead(PERIOD)
    lead.record(0.050, late=False)
    for _ in range(7):
        lead.record(0.001, late=False)
    assert lead.seconds == pytest.approx(0.052)
    lead.record(0.001, late=False)
    assert lead.ages == (0.001,) * 8 and lead.seconds == pytest.approx(2 * PERIOD)


def test_a_late_plan_doubles_the_lead_up_to_the_cap() -> None:
    lead = SwitchLead(PERIOD)
    expected = [0.04, 0.08, 0.16, 0.25, 0.25]
    for value in expected:
        lead.record(0.001, late=True)
        assert lead.seconds == pytest.approx(value)


def test_lead_is_capped() -> None:
    lead = SwitchLead(PERIOD)
    lead.record(3.0, late=False)  # an MCU clock jump
    assert lead.seconds == 0.25


def _reference(period: float, records: list[tuple[float, bool]]) -> list[float]:
    ages: list[float] = []
    seconds, out = 0.02, []
    for age, late in records:
        ages = [*ages, age][-8:]
        value = max(max(ages) + period, 2 * period)
        if late:
            value = max(value, 2 * seconds)
        seconds = min(value, 0.25)
        out.append(seconds)
    return out


@settings(max_examples=100, deadline=None, derandomize=True, database=None)
@given(period=st.floats(1e-3, 0.02), records=st.lists(st.tuples(st.floats(0.0, 0.4), st.booleans()), max_size=30))
def test_lead_follows_its_formula(period: float, records: list[tuple[float, bool]]) -> None:
    lead = SwitchLead(period)
    got = []
    for age, late in records:
        lead.record(age, late)
        got.append(lead.seconds)
        assert 2 * period - 1e-15 <= lead.seconds <= 0.25
    assert got == pytest.approx(_reference(period, records), abs=1e-15)
