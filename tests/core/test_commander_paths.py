"""The commander along paths that change under it: switches to a replacement, the path clock (a stalled host
resumes the path one period on, never jumping), and the controlled stop."""

from __future__ import annotations

import numpy as np
import pytest

from service.core.commander import Advance
from service.trajectory import plan
from tests.core.commander_helpers import (
    GEOMETRY,
    HOME,
    LIMITS,
    PERIOD,
    Ticks,
    _Jump,
    _moving,
    _schedule,
    held,
    near_home,
)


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
