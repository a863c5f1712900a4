"""Planning: goal pose → time-scaled `Trajectory`, checked whole by batch IK before anything moves (`plan`);
and the controlled stop (`stop_trajectory`).

The shape of a path and the fastest time scaling the limits allow for it come from `service.trajectory.shape`;
here the path is sampled and checked (`_check_path`: every sample reachable, within the drive limits and well
conditioned), and its time scaling stretched until the drive rates found are within the drive speed limit too.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from kinematics import (
    Geometry,
    Pose,
    UnreachablePose,
    condition_numbers,
    inverse,
    inverse_displaced_conditioned,
)
from service.trajectory.errors import GoalTooFast, InvalidGoal, PathRefused, RefusalCause, TrajectoryError
from service.trajectory.goals import _check_pose, _finite
from service.trajectory.limits import MotionLimits, Twist
from service.trajectory.profile import _Profile
from service.trajectory.sampling import Trajectory
from service.trajectory.shape import _caps, _check_duration, _norm, _profile, _Shape, _shape, _triple

__all__ = ["plan", "stop_trajectory"]

FloatArray = NDArray[np.float64]

# Stretch attempts for the drive speed limit. Without a blend one attempt is exact; a blend is not a pure
# time scaling of the path, so it can take a few.
_DRIVE_STRETCH_ATTEMPTS = 6
# The most samples a path check takes: a trajectory longer than this many check steps (50 s at 5 ms) is sampled
# proportionally coarser. Its samples stay close in space (10 000 over the whole workspace are ~0.02 mm and 0.01°
# apart), and it moves slowly; without the cap a `duration` of days from the network would ask for gigabytes.
_MAX_CHECK_SAMPLES = 10_000


def plan(
    geometry: Geometry,
    start: Pose,
    goal: Pose,
    limits: MotionLimits,
    *,
    start_twist: Twist | None = None,
    duration: float | None = None,
    check_step: float = 0.005,
) -> Trajectory:
    """Plan and check the path from ``start`` to ``goal``.

    The path is a straight line in position and a rotation about one base-frame axis (slerp), both driven
    by one path parameter s(t) so they arrive together. s(t) is trapezoidal: the shortest profile within
    ``limits.linear_*`` and ``limits.angular_*``, then stretched (slower cruise) until the drive rates of the
    sampled path (finite differences of batch IK every ``check_step`` seconds) are within
    ``limits.drive_speed``. With ``duration`` the profile is stretched to last exactly that long.

    Replacing a moving goal (``start_twist`` non-zero): the commanded velocity must not jump. The path is

        p(t) = p0 + s(t)·(Δp − D) + b(t),   b(t) = v0·τ·ψ(t/τ),   ψ(u) = u − u² + u³/3 (u ≤ 1),  D = v0·τ/3

    so p(0) = p0, ṗ(0) = v0 (ṡ(0) = 0, ψ'(0) = 1) and p(T) = goal. The blend's velocity v0·(1 − u)² decays
    monotonically to zero; the offset it leaves, D, is bounded by |v0|·τ/3 and taken out of the straight line.
    With τ = 3|v0|/a_max the blend uses at most 2/3 of the acceleration limit (2|v0|/τ at t = 0) and the line
    is given the remaining 1/3 while the blend lasts; then the line's speed ≤ (a_max/3)·t and the blend's
    ≤ |v0| − (a_max/3)·t, so the sum never exceeds max(|v0|, v_max) and the acceleration never a_max.
    Orientation does the same on rotation vectors, R(t) = Exp(s(t)·(c − Dω) + bω(t))·R0, whose angular
    velocity J_l(·)·ċ has norm ≤ |ċ| (the left Jacobian's singular values are ≤ 1): the same speed bound; the
    acceleration bound holds up to a term of order |c|·|ċ|², a few per cent of α_max in the workspace.
    Without a blend the axis is constant and every bound is exact.

    Parameters
    ----------
    geometry : kinematics.Geometry
    start : Pose
        The current commanded pose (base frame, SI).
    goal : Pose
    limits : MotionLimits
    start_twist : Twist, optional
        The current commanded velocity (base frame); None or zero starts at rest.
    duration : float, optional
        Seconds; stretches the motion to this length.
    check_step : float
        Seconds between the IK-checked samples; longer for a trajectory of more than 10 000 of them, which is
        checked at 10 000 evenly spaced samples.

    Returns
    -------
    Trajectory
        A goal equal to the start (at rest) gives a trajectory that holds the start for ``duration`` (zero long
        without one: done at once).

    Raises
    ------
    InvalidGoal
        A NaN or infinite component, naming it (``"goal.z"``), a non-positive duration or check_step, or a goal
        so far away (near a float's range) that no path to it can be timed.
    GoalTooFast
        ``duration`` is shorter than the fastest feasible; ``.limit`` names the binding limit's config key.
    PathRefused
        A sample is unreachable, passes a drive limit or is near-singular (condition number above
        ``limits.max_condition``); ``.at`` is the path parameter there.
    """
    _check_pose(start, "start")
    _check_pose(goal, "goal")
    twist = start_twist if start_twist is not None else Twist.zero()
    v0 = _finite(twist.linear, ("x", "y", "z"), "start_twist.linear")
    w0 = _finite(twist.angular, ("x", "y", "z"), "start_twist.angular")
    if duration is not None and not (math.isfinite(duration) and duration > 0.0):
        raise InvalidGoal("duration", duration, "must be positive and finite")
    if not (math.isfinite(check_step) and check_step > 0.0):
        raise InvalidGoal("check_step", check_step, "must be positive and finite")

    shape = _shape(start, goal, limits, v0, w0)
    if not shape.blending and not shape.straight:
        # Already there, at rest: nothing to check, and nothing moves. A duration asked for is still honoured
        # (the goal holds that long), so that a caller timing its steps by the answer gets what it asked for.
        return shape.trajectory(_Profile(((0.0, 0.0, 0.0, 0.0),), 0.0 if duration is None else duration))

    drive_rate_cap = math.inf
    for _ in range(_DRIVE_STRETCH_ATTEMPTS):
        caps = _caps(shape, limits, drive_rate_cap)
        try:
            if duration is not None:
                _check_duration(shape, caps, duration)
            profile = _profile(shape, caps, duration)
        except ValueError as exc:
            if isinstance(exc, TrajectoryError):
                raise
            # Only a path whose length is near a float's range has no time scaling: its caps underflow.
            raise InvalidGoal("goal", _triple(goal.position), "too far from the start to time a path to it") from exc
        trajectory = shape.trajectory(profile)
        peak, gain = _check_path(geometry, trajectory, limits, check_step)
        if peak <= limits.drive_speed * (1.0 + 1e-6):
            return trajectory
        if duration is not None:
            raise GoalTooFast("drive_speed_deg_s", duration, None)
        # Without a blend the drive rates are dq/ds·ṡ, so capping ṡ at drive_speed/max|dq/ds| is exact; with
        # one, part of the drive motion does not scale with ṡ and the ratio is only a step towards it.
        rate = profile.peak_rate()
        step = rate * limits.drive_speed / peak * 0.999
        drive_rate_cap = min(step, limits.drive_speed / gain * 0.999) if not shape.blending else step
    raise GoalTooFast("drive_speed_deg_s", math.nan, None)


def _sample_times(duration: float, step: float) -> FloatArray:
    # Capped before math.ceil: a path of 1e306 s (a goal 1e305 m away) over 5 ms is an infinite count.
    steps = duration / step
    count = max(math.ceil(steps), 1) if steps < _MAX_CHECK_SAMPLES else _MAX_CHECK_SAMPLES
    times: FloatArray = np.linspace(0.0, duration, count + 1)
    return times


def _check_path(
    geometry: Geometry, trajectory: Trajectory, limits: MotionLimits, step: float
) -> tuple[float, float]:
    """Refuse the path if a sample fails IK or conditioning; else return its drive-rate figures.

    Returns
    -------
    peak : float
        Largest drive rate over the samples, rad/s (finite differences in time).
    gain : float
        Largest |Δθ|/Δs, rad per unit path parameter (what the rate is per unit ṡ without a blend).
    """
    times = _sample_times(trajectory.duration, step)
    translations, rotvecs, s = trajectory._moves(times)
    s[-1] = 1.0  # the goal, not the profile's rounding of it
    xyzrpy, joints, reachable, conditioned = inverse_displaced_conditioned(
        geometry, trajectory.start, translations, rotvecs, limits.max_condition)

    bad = np.flatnonzero(~reachable)
    first_bad = int(bad[0]) if bad.size else len(xyzrpy)
    # Before the first unreachable sample every arm reaches, so every number is finite or inf (singular).
    singular = np.flatnonzero(~conditioned[:first_bad])
    if singular.size:
        i = int(singular[0])
        number = float(condition_numbers(geometry, xyzrpy[i:i + 1], joints[i:i + 1])[0])
        raise PathRefused("singular", (), (f"condition number {number:.4g} > {limits.max_condition:.4g}",),
                          float(s[i]))
    if bad.size:
        pose = trajectory.goal if first_bad == len(xyzrpy) - 1 else Pose.from_xyzrpy(*xyzrpy[first_bad].tolist())
        try:
            inverse(geometry, pose)
        except UnreachablePose as exc:
            raise _refusal(exc, float(s[first_bad])) from exc
        why = ("inverse_batch found this pose unreachable",)
        raise PathRefused("unreachable", (), why, float(s[first_bad]))

    drives = joints[:, :, 0]
    dq = np.abs(np.diff(drives, axis=0))
    dt = np.diff(times)
    peak = float(np.max(dq / dt[:, None])) if dq.size else 0.0
    ds = np.diff(s)
    moving = ds > 1e-12
    gain = float(np.max(dq[moving] / ds[moving, None])) if np.any(moving) else 0.0
    return peak, gain


def _refusal(exc: UnreachablePose, at: float) -> PathRefused:
    # UnreachablePose names its causes only in words; a drive limit is reported as such by the kinematics.
    only_drive_limits = bool(exc.reasons) and all("drive limit" in r for r in exc.reasons)
    cause: RefusalCause = "drive_limit" if only_drive_limits else "unreachable"
    return PathRefused(cause, exc.arms, exc.reasons, at)


def stop_trajectory(start: Pose, twist: Twist, limits: MotionLimits) -> Trajectory:
    """A controlled stop: decelerate along the current velocity to rest, then hold.

    Linear and angular velocity ramp down together, v(t) = v0·(1 − t/T), ω(t) = ω0·(1 − t/T), with
    T = max(|v0|/a_max, |ω0|/α_max), so neither deceleration exceeds its limit and the platform stays on the
    line (and rotation axis) it was moving along: a stop issued on a planned straight-line path ends on that
    path, no farther than its goal, because the plan never decelerates harder than the limits.

    Raises
    ------
    InvalidGoal
        A NaN or infinite component in ``start`` or ``twist``, or a twist so large that the stopping distance
        overflows, naming it (``"twist.linear"``).
    """
    from scipy.spatial.transform import Rotation  # lazily, as in _rotvec_between
    _check_pose(start, "start")
    v0 = _finite(twist.linear, ("x", "y", "z"), "twist.linear")
    w0 = _finite(twist.angular, ("x", "y", "z"), "twist.angular")
    duration = max(_norm(v0) / limits.linear_accel,
                   _norm(w0) / limits.angular_accel)
    zero = np.zeros(3)
    if duration == 0.0:
        return _Shape(start, start, zero, zero, zero, 0.0, zero, 0.0).trajectory(
            _Profile(((0.0, 0.0, 0.0, 0.0),), 0.0))
    # A finite twist can still be one no stop can be planned from: 1e308 m/s overflows the stopping distance.
    with np.errstate(over="ignore", invalid="ignore"):
        dp = v0 * (0.5 * duration)
        c = w0 * (0.5 * duration)
        end = start.position + dp
    for name, values in (("twist.linear", end), ("twist.angular", c)):
        if not (math.isfinite(duration) and np.isfinite(values).all()):
            raise InvalidGoal(name, _triple(v0 if name == "twist.linear" else w0),
                              "too fast to plan a stop from (the stopping distance overflows)")
    rotation = Rotation.from_rotvec(c).as_matrix() @ start.rotation
    goal = Pose.from_rotation_matrix(end, rotation)
    # s(t) = 2t/T − t²/T²: ṡ(0)·dp = v0, ṡ(T) = 0, s(T) = 1.
    profile = _Profile(((0.0, 0.0, 2.0 / duration, -2.0 / (duration * duration)),), duration)
    return _Shape(start, goal, dp, c, zero, 0.0, zero, 0.0).trajectory(profile)
