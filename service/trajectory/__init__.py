"""Goal pose → time-scaled path, checked whole before anything moves.

A path is a straight line in position and a slerp in orientation (rotation about one axis fixed in the base
frame), driven by one normalised path parameter ``s(t)`` from 0 to 1 so that position and orientation arrive
together. ``s(t)`` is a piecewise-constant-acceleration (trapezoidal) profile, the shortest one that respects
the linear and angular speed and acceleration limits; it is then stretched until the drive speeds, found by
finite differences of batch IK over the sampled path, are within the drive speed limit too.

Everything here is SI: metres, radians, seconds. Configuration comes in mm/s, deg/s, … through
`MotionLimits.from_config`.

Replacing a moving goal (``start_twist`` non-zero) must not jerk the platform: see `plan` for the blend that
keeps the commanded pose and velocity continuous at the switch, and for its bounds.

Modules, each importable on its own but used through this package's names:

- `errors`: `TrajectoryError` and its kinds (`InvalidLimits`, `InvalidGoal`, `GoalTooFast`, `PathRefused`);
- `limits`: `MotionLimits`, `Twist`;
- `profile`: the time scaling s(t) (trapezoid) and the blend that fades out a replaced goal's velocity;
- `sampling`: `Trajectory` (what the control core samples every tick) and `TrajectorySample`;
- `goals`: goals from outside (`pose_from_xyzrpy`, `compose_relative`), their numbers checked;
- `shape`: a path's shape (the line, the rotation, the blend) and the fastest time scaling the limits allow;
- `planner`: `plan` with its whole-path IK check, and `stop_trajectory`.
"""

from __future__ import annotations

from service.trajectory.errors import GoalTooFast, InvalidGoal, InvalidLimits, PathRefused, TrajectoryError
from service.trajectory.goals import compose_relative, pose_from_xyzrpy
from service.trajectory.limits import LIMIT_RANGES, MotionLimits, Twist
from service.trajectory.planner import plan, stop_trajectory
from service.trajectory.sampling import Trajectory, TrajectorySample

__all__ = [
    "LIMIT_RANGES",
    "GoalTooFast",
    "InvalidGoal",
    "InvalidLimits",
    "MotionLimits",
    "PathRefused",
    "Trajectory",
    "TrajectoryError",
    "TrajectorySample",
    "Twist",
    "compose_relative",
    "plan",
    "pose_from_xyzrpy",
    "stop_trajectory",
]
