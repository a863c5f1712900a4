"""The commander's last line of safety, tick by tick: drive limits, the per-tick drive-speed clamp, the commanded
pose as the forward kinematics of the commanded angles, arrival only at the end pose, and the path clock that
advances at most one period per command (a stalled host is not a jump).

Trajectories come from `plan` (goals near home, replaced, stopped and re-limited at random points) and are also
built by hand (`_Jump`, `_Unreachable`) to bypass the planner's whole-path check: the clamp must hold whatever a
trajectory says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, KinematicsError, Pose, inverse
from protocol import ANGLE_RESOLUTION_DEG, Setpoint
from service.core.commander import Advance, Command, Commander
from service.trajectory import MotionLimits, Trajectory, TrajectoryError, TrajectorySample, Twist, plan

PERIOD = 0.002  # s, the default 500 Hz
WIRE_STEP = math.radians(ANGLE_RESOLUTION_DEG)
LIMITS = MotionLimits()
# IK of the commanded pose must give the commanded angles to about this (FK and Newton both converge to 1e-12).
FK_TOLERANCE = 1e-7
# Derandomized, so a failure is the same on every run; no shrinking: a failing case is hundreds of ticks long and
# shrinking it would take minutes.
PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.generate], suppress_health_check=[HealthCheck.too_slow])

GEOMETRY = Geometry.default()
HOME = GEOMETRY.home


def _home_joints() -> tuple[np.ndarray, np.ndarray]:
    ik = inverse(GEOMETRY, HOME)
    return ik.drive_angles, ik.joints


def held(t: float = 0.0, limits: MotionLimits = LIMITS) -> Commander:
    """A commander holding home from MCU time `t`, as `enable` leaves it."""
    commander = Commander(GEOMETRY, limits, PERIOD)
    angles, joints = _home_joints()
    commander.hold(HOME, angles, joints, t)
    return commander


def near_home(dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
              yaw: float = 0.0) -> Pose:
    """Home displaced by mm and degrees."""
    x, y, z = HOME.position.tolist()
    return Pose.from_xyzrpy(x + dx * 1e-3, y + dy * 1e-3, z + dz * 1e-3, math.radians(roll), math.radians(pitch),
                            math.radians(yaw))


def end_pose(trajectory: Trajectory | _Jump) -> Pose:
    return trajectory.sample(trajectory.duration + 1.0).pose


@dataclass(frozen=True)
class _Jump:
    """A hand-built trajectory the planner would never make: it asks for `goal` after `duration` (tiny), holding
    `start` until then. Only `sample` and `duration` are what the commander uses."""

    start: Pose
    goal: Pose
    duration: float = 1e-6

    def sample(self, t: float) -> TrajectorySample:
        if t >= self.duration:
            return TrajectorySample(self.goal, Twist.zero(), True)
        return TrajectorySample(self.start, Twist.zero(), False)


class Ticks:
    """Drives a commander tick by tick as the core does (`compute` for the next MCU time, then `advance`) and
    checks every SETPOINT against the commander's guarantees.

    Args:
        commander: an active commander.
    """

    def __init__(self, commander: Commander) -> None:
        self.commander = commander
        lo, hi = (float(v) for v in GEOMETRY.drive_limits)
        self.lo, self.hi = lo, hi
        self.wire: np.ndarray | None = None  # the last SETPOINT as the MCU decodes it
        self.outcomes: list[Advance] = []
        self.commands: list[Command] = []

    def tick(self) -> tuple[Command, Advance]:
        commander = self.commander
        step = commander.limits.drive_speed * commander.period
        previous = commander.angles.copy()
        cmd = commander.compute(commander.time + commander.delay + commander.period)
        assert cmd.sendable, f"no SETPOINT: {cmd.error}"
        angles = np.array(cmd.angles)
        assert np.all(angles >= self.lo) and np.all(angles <= self.hi), f"outside the drive limits: {angles}"
        assert np.all(np.abs(angles - previous) <= step * (1 + 1e-12)), (
            f"drive moved {math.degrees(float(np.max(np.abs(angles - previous)))):.4f}° in a tick, "
            f"clamp {math.degrees(step):.4f}°")
        wire = np.array(Setpoint.unpack(Setpoint(tuple(cmd.angles.tolist())).pack()).angles)
        if self.wire is not None:
            assert np.all(np.abs(wire - self.wire) <= step + WIRE_STEP + 1e-12)
        self.wire = wire
        outcome = commander.advance(cmd)
        if outcome in (Advance.ARRIVED, Advance.STOPPED):
            assert cmd.trajectory is not None and not cmd.clamped
            assert cmd.pose == end_pose(cmd.trajectory), "arrived away from the trajectory's end pose"
        if cmd.clamped:
            assert outcome not in (Advance.ARRIVED, Advance.STOPPED)
        self.outcomes.append(outcome)
        self.commands.append(cmd)
        return cmd, outcome

    def check_pose_is_fk(self, cmd: Command) -> None:
        """The pose the daemon reports is the one the drives were told: IK of it gives the commanded angles."""
        back = inverse(GEOMETRY, cmd.pose, seed=cmd.joints).drive_angles
        assert np.max(np.abs(back - cmd.angles)) <= FK_TOLERANCE, (
            f"commanded pose is {math.degrees(float(np.max(np.abs(back - cmd.angles)))):.4f}° of drive away "
            f"from the commanded angles (clamped={cmd.clamped})")

    def until_arrived(self, max_ticks: int, *, fk: bool = True) -> int:
        """Ticks until `Advance.ARRIVED` (or a stop's `STOPPED`) with nothing scheduled (0 if not moving); returns
        how many it took."""
        if not self.commander.moving:
            return 0
        for n in range(1, max_ticks + 1):
            cmd, outcome = self.tick()
            if fk:
                self.check_pose_is_fk(cmd)
            if outcome in (Advance.ARRIVED, Advance.STOPPED) and self.commander.scheduled is None:
                return n
        raise AssertionError(f"not arrived within {max_ticks} ticks")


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


# ---------------------------------------------------------------------------------------------- switches

def _moving() -> Commander:
    commander = held()
    commander.start(plan(GEOMETRY, HOME, near_home(4, 0, 2), LIMITS), 0.0)
    commander.advance(commander.compute(PERIOD))
    return commander


def _schedule(c: Commander) -> None:
    assert c.trajectory is not None
    switch_at = c.time + 3 * PERIOD
    sample = c.trajectory.sample(switch_at - c.t0)
    c.schedule(plan(GEOMETRY, sample.pose, near_home(-2, 1, 0), LIMITS, start_twist=sample.twist), switch_at)


def test_computing_ahead_changes_nothing() -> None:
    """`compute` is pure: a command worked out ahead and thrown away (a command came between ticks) leaves the
    state as it was, so the one computed after the change is the same as if it had never been."""
    commander = _moving()
    t = commander.time + PERIOD
    first = commander.compute(t)
    for _ in range(3):
        commander.compute(t + PERIOD)
    again = commander.compute(t)
    np.testing.assert_array_equal(first.angles, again.angles)
    assert first.clock == again.clock and first.pose == again.pose


def test_a_switch_takes_over_at_its_time() -> None:
    commander = _moving()
    _schedule(commander)
    assert commander.scheduled is not None
    switch_at = commander.scheduled[1]
    while True:
        t = commander.time + PERIOD
        outcome = commander.advance(commander.compute(t))
        if t >= switch_at:
            break
        assert outcome is Advance.MOVING
    assert outcome is Advance.SWITCHED and commander.scheduled is None


def test_no_arrival_while_a_replacement_is_scheduled() -> None:
    """The old path ends before the switch: it holds its end (no "arrived", which would finish the new goal's
    predecessor twice), the replacement takes over at the switch, and only its end is an arrival."""
    commander = held()
    old = _Jump(HOME, near_home(0, 0, 0.01))  # done after one tick
    commander.start(old, 0.0)
    switch_at = 5 * PERIOD
    commander.schedule(plan(GEOMETRY, old.goal, near_home(2, 0, 0), LIMITS), switch_at)
    ticks = Ticks(commander)
    while commander.time + PERIOD < switch_at - 1e-9:
        assert ticks.tick()[1] is Advance.MOVING
    assert ticks.tick()[1] is Advance.SWITCHED
    ticks.until_arrived(1000)
    assert commander.pose == near_home(2, 0, 0)
    assert ticks.outcomes.count(Advance.ARRIVED) == 1


def test_a_switch_after_an_arrival_takes_over_from_the_held_end() -> None:
    """A replacement planned while the old path moved, installed after it arrived (no command in between: the
    plan is still good): the commander holds the old end until the switch, then follows the replacement from
    there, which starts at that end at rest."""
    commander = held()
    old = plan(GEOMETRY, HOME, near_home(0, 0, 0.5), LIMITS)
    commander.start(old, 0.0)
    ticks = Ticks(commander)
    switch_at = old.duration + 5 * PERIOD
    sample = old.sample(switch_at)
    ticks.until_arrived(1000)
    commander.schedule(plan(GEOMETRY, sample.pose, near_home(1, 0, 0.5), LIMITS, start_twist=sample.twist),
                       switch_at)
    while commander.time + PERIOD < switch_at - 1e-9:
        cmd, outcome = ticks.tick()
        assert outcome is Advance.HOLDING and cmd.pose == old.goal
    assert ticks.tick()[1] is Advance.SWITCHED
    ticks.until_arrived(1000)
    assert commander.pose == near_home(1, 0, 0.5)


# ---------------------------------------------------------------------------------------------- the path clock

def test_a_stalled_host_resumes_the_path_one_period_on() -> None:
    """The STATE answered after a stall is 30 ticks later than the last: the command is one period further
    along the path, not 30 (which the MCU would apply in one tick), and the path is then that late throughout."""
    commander = _moving()
    ticks = Ticks(commander)
    for _ in range(10):
        ticks.tick()
    clock, angles = commander.time, commander.angles.copy()
    stalled = commander.time + commander.delay + 30 * PERIOD
    cmd = commander.compute(stalled)
    assert cmd.clock == pytest.approx(clock + PERIOD, abs=1e-12)
    assert float(np.max(np.abs(cmd.angles - angles))) <= LIMITS.drive_speed * PERIOD * (1 + 1e-12)
    commander.advance(cmd)
    assert commander.delay == pytest.approx(29 * PERIOD, abs=1e-12)
    after = commander.compute(stalled + PERIOD)
    assert after.clock == pytest.approx(clock + 2 * PERIOD, abs=1e-12)


def test_hold_path_repeats_the_last_point() -> None:
    """`hold_path`: the last command may reach the MCU within this tick, so this one does not move along."""
    commander = _moving()
    Ticks(commander).tick()
    cmd = commander.compute(commander.time + commander.delay + PERIOD, hold_path=True)
    assert cmd.clock == commander.time
    np.testing.assert_allclose(cmd.angles, commander.angles, atol=1e-9)


def test_holding_follows_the_mcu_clock() -> None:
    """Holding, there is no path to hold up: the clock follows MCU time however long since the last command,
    so that a goal from rest after a batch of unanswered STATEs starts at once."""
    commander = held(0.0)
    cmd = commander.compute(50 * PERIOD)
    assert cmd.clock == 50 * PERIOD
    commander.advance(cmd)
    assert commander.delay == 0.0


# ---------------------------------------------------------------------------------------------- stop

def test_stop_decelerates_then_holds() -> None:
    goal = near_home(5, 5, 0)
    commander = held()
    trajectory = plan(GEOMETRY, HOME, goal, LIMITS)
    commander.start(trajectory, 0.0)
    ticks = Ticks(commander)
    for _ in range(round(0.4 * trajectory.duration / PERIOD)):  # well into the motion, at speed
        ticks.tick()
    speed = float(np.linalg.norm(commander.twist.linear))
    assert speed > 0.01
    at_stop = commander.pose.position.copy()
    assert commander.stop() is True
    assert commander.moving
    n = ticks.until_arrived(1000)
    assert ticks.outcomes[-1] is Advance.STOPPED
    travelled = float(np.linalg.norm(commander.pose.position - at_stop))
    # It keeps moving along its velocity, v²/(2a) of it, then holds short of the goal.
    assert n > 1
    assert travelled == pytest.approx(speed * speed / (2 * LIMITS.linear_accel), rel=0.05)
    assert float(np.linalg.norm(goal.position - commander.pose.position)) > 1e-4
    held_pose = commander.pose
    for _ in range(3):
        cmd, outcome = ticks.tick()
        assert outcome is Advance.HOLDING and cmd.pose == held_pose
    assert commander.stop() is False


def test_stop_when_not_moving_does_nothing() -> None:
    commander = held()
    assert commander.stop() is False
    assert not commander.moving
    commander = _moving()
    commander.release()
    assert commander.stop() is False and not commander.moving
