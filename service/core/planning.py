"""Goal planning from a published basis, on any thread; and how far ahead a replacement switches.

Checking a whole path takes a millisecond or more, longer than a tick, and must not hold up the SETPOINTs. So a
goal is planned off the core's thread from the command state the core publishes after every tick (`PlanBasis`),
and the core only installs the result while the generation planned at is the newest (no command since: the
generation rule of `service.core.decider`); ticks alone keep a plan valid, since its times are on the commander's
path clock and a switch still ahead is taken at that point of the old path whatever the ticks did. A goal that replaces
a moving one takes over at a switch time a little ahead: the old trajectory runs on until then and the new one
starts at exactly that pose and velocity. `SwitchLead` picks how far ahead, from how long recent plans took to
reach the core. Pure: no asyncio; the planning time is measured with `perf_counter` only to be reported.
"""

from __future__ import annotations

import collections
import contextlib
import time
from dataclasses import dataclass
from typing import NamedTuple

from kinematics import Geometry, Pose, PoseError
from service.core.commander import CommandBasis
from service.model import Mode
from service.trajectory import (
    InvalidGoal,
    MotionLimits,
    Trajectory,
    TrajectoryError,
    Twist,
    compose_relative,
    plan,
)

__all__ = ["GoalAsk", "PlanBasis", "Planned", "SwitchLead", "plan_goal", "warm_up"]

_LEAD_FIRST_S = 0.02
_LEAD_MIN_PERIODS = 2
_LEAD_MAX_S = 0.25


class PlanBasis(NamedTuple):
    """What a goal is planned from: the generation it is valid for, the mode, the goal in force (its target) and
    the commander's state."""

    generation: int
    mode: Mode
    goal: Pose | None
    command: CommandBasis


class GoalAsk(NamedTuple):
    """A goal as it was asked for: what `plan_goal` plans, and plans again from a newer basis if it must."""

    pose: Pose
    duration: float | None
    relative: bool


@dataclass(frozen=True, slots=True)
class Planned:
    """A goal planned at `generation`: its trajectory, or the refusal (raised only while that generation is the
    newest: a refusal from a stale state is planned again)."""

    generation: int
    basis_time: float  # path clock of the tick planned from
    target: Pose
    switch_at: float | None  # path clock the new trajectory takes over at; None from rest
    trajectory: Trajectory | None
    error: TrajectoryError | None
    seconds: float  # planning time, host
    ask: GoalAsk | None = None  # what was planned (None: a trajectory installed as it is, as tests do)


def plan_goal(
    geometry: Geometry, basis: PlanBasis, pose: Pose, duration: float | None, relative: bool, lead: float
) -> Planned | None:
    """Plan `pose` (relative to the goal in force, or else to the commanded pose, if `relative`) from `basis`,
    switching `lead` s past the basis tick when a trajectory is in force. None when the basis is not enabled.

    A refusal (`TrajectoryError`; a `kinematics.PoseError` becomes `InvalidGoal`) is in `Planned.error`."""
    if basis.mode not in (Mode.ENABLED, Mode.MOVING):
        return None
    command = basis.command
    started = time.perf_counter()
    old = command.trajectory if command.scheduled is None else command.scheduled[0]
    old_t0 = command.t0 if command.scheduled is None else command.scheduled[1]
    if old is None:
        switch_at, start_pose, start_twist = None, command.pose, Twist.zero()
    else:
        switch_at = max(command.time + lead, old_t0)
        sample = old.sample(switch_at - old_t0)
        start_pose, start_twist = sample.pose, sample.twist
    base = basis.goal if basis.goal is not None else command.pose
    target, trajectory, error = base, None, None
    try:
        target = compose_relative(base, pose.xyzrpy()) if relative else pose
        trajectory = plan(geometry, start_pose, target, command.limits, start_twist=start_twist, duration=duration)
    except TrajectoryError as exc:
        error = exc
    except PoseError as exc:
        # A pose the kinematics cannot hold (numbers past what its arithmetic keeps finite) is the goal's fault,
        # refused as such (422), not a bug in the daemon (500).
        error = InvalidGoal("goal", [float(v) for v in pose.xyzrpy()], str(exc))
    return Planned(basis.generation, command.time, target, switch_at, trajectory, error,
                   time.perf_counter() - started, GoalAsk(pose, duration, relative))


class SwitchLead:
    """How far past the basis tick a replacement switches.

    At first 20 ms; then a period more than the oldest of the last few plans' ages at install (MCU time from the
    tick planned from to the install), so that a plan reaches the core before its switch (else it is planned
    again) without every replacement waiting 20 ms. A plan that arrives late doubles the lead.
    """

    def __init__(self, period: float) -> None:
        self.period = period
        self.seconds = _LEAD_FIRST_S
        self._ages: collections.deque[float] = collections.deque(maxlen=8)

    @property
    def ages(self) -> tuple[float, ...]:
        return tuple(self._ages)

    def record(self, age: float, late: bool) -> None:
        """A plan `age` s old (MCU time) reached the core; `late`: after its switch time."""
        self._ages.append(age)
        lead = max(max(self._ages) + self.period, _LEAD_MIN_PERIODS * self.period)
        if late:
            lead = max(lead, 2.0 * self.seconds)
        self.seconds = min(lead, _LEAD_MAX_S)  # bounded, should the MCU's clock ever jump


def warm_up(geometry: Geometry, limits: MotionLimits) -> None:
    """Plan one small move from home and throw it away, so that the first real goal does not pay for what planning
    loads once (scipy's rotations, imported lazily for the REST API's sake: ~0.5-1 s here, which the first goal's
    latency would otherwise show). A refusal is as good as a plan for this."""
    home = geometry.home
    target = home.moved((0.0, 0.0, 0.001), (0.0, 0.0, 0.01))
    with contextlib.suppress(TrajectoryError):
        plan(geometry, home, target, limits)
