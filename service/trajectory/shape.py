"""A path's shape and how fast it may be driven: what `plan` fixes before it checks anything.

The shape (`_Shape`, made by `_shape`) is the straight line, the rotation about one base-frame axis and the blend
that fades out a replaced goal's velocity; the motion limits cap the rate and acceleration of its path parameter
(`_caps`), which give its time scaling (`_profile`, the fastest trapezoid within them, or one of a given
duration); `_check_duration` names the limit a duration too short breaks. No kinematics here: the drive speed
limit reaches this as one more rate cap, which `plan` finds by checking the sampled path
(`service.trajectory.planner`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics import Pose
from service.trajectory.errors import GoalTooFast
from service.trajectory.limits import MotionLimits, Twist
from service.trajectory.profile import _Profile, _trapezoid
from service.trajectory.sampling import Trajectory, TrajectorySample

FloatArray = NDArray[np.float64]

# Share of the acceleration budget given to the blend that fades out a replaced goal's velocity; the
# straight-line part gets the rest. 2/3 is what makes the speed bound in `plan` come out exact.
_BLEND_SHARE = 2.0 / 3.0
# Relative slack on comparisons against limits, so that a profile built exactly at a limit is not refused
# for rounding.
_RTOL = 1e-9
_NEGLIGIBLE = 1e-12


def _rotvec_between(start: Pose, goal: Pose) -> FloatArray:
    """Rotation vector (3,) in the base frame taking start's orientation to goal's: R1 = Exp(c)·R0."""
    # Imported here, not at the top: the REST API's process imports this package for its errors and must not pay
    # scipy's ~28 MB for planning it never does (a plan is milliseconds; the import, once, is nothing beside it).
    from scipy.spatial.transform import Rotation

    # Both are a Pose's orthonormal matrices, so scipy's check of the product (a third of the call) is skipped.
    rotvec: FloatArray = Rotation.from_matrix(goal.rotation @ start.rotation.T, assume_valid=True).as_rotvec()
    return rotvec


@dataclass(frozen=True, slots=True)
class _Shape:
    """The geometric part of a plan (everything but the time scaling)."""

    start: Pose
    goal: Pose
    dp: FloatArray  # straight-line displacement the profile drives, m
    c: FloatArray  # rotation vector the profile drives, rad
    v0: FloatArray
    tau_lin: float
    w0: FloatArray
    tau_ang: float

    @property
    def blending(self) -> bool:
        return self.tau_lin > 0.0 or self.tau_ang > 0.0

    @property
    def straight(self) -> bool:
        """Whether the path parameter drives any motion (a straight line or a rotation), beside the blend."""
        return bool(np.any(self.dp) or np.any(self.c))

    def trajectory(self, profile: _Profile) -> Trajectory:
        final = TrajectorySample(self.goal, Twist.zero(), True)
        return Trajectory(
            start=self.start,
            goal=self.goal,
            duration=profile.duration,
            _profile=profile,
            _dp=_triple(self.dp),
            _c=_triple(self.c),
            _lin_blend=(*_triple(self.v0), self.tau_lin),
            _ang_blend=(*_triple(self.w0), self.tau_ang),
            _final=final,
        )


def _norm(v: FloatArray) -> float:
    # math.hypot, not np.linalg.norm: on a 3-vector numpy's dispatch is most of the cost, and planning runs with
    # cold caches in the daemon, where every layer of code touched costs several times its warm figure.
    return math.hypot(*v.tolist())


def _triple(v: ArrayLike) -> tuple[float, float, float]:
    x, y, z = np.asarray(v, dtype=np.float64).tolist()
    return float(x), float(y), float(z)


@dataclass(frozen=True, slots=True)
class _Caps:
    """Caps on the path parameter's rate and acceleration, with the config key that sets each."""

    rate: float
    rate_key: str
    accel_up: float
    accel_down: float
    accel_key: str


def _caps(shape: _Shape, limits: MotionLimits, drive_rate_cap: float) -> _Caps:
    length = _norm(shape.dp)
    angle = _norm(shape.c)
    rates = {
        "linear_speed_mm_s": limits.linear_speed / length if length > 0 else math.inf,
        "angular_speed_deg_s": limits.angular_speed / angle if angle > 0 else math.inf,
        "drive_speed_deg_s": drive_rate_cap,
    }
    lin_share = 1.0 - _BLEND_SHARE if shape.tau_lin > 0 else 1.0
    ang_share = 1.0 - _BLEND_SHARE if shape.tau_ang > 0 else 1.0
    ups = {
        "linear_accel_mm_s2": lin_share * limits.linear_accel / length if length > 0 else math.inf,
        "angular_accel_deg_s2": ang_share * limits.angular_accel / angle if angle > 0 else math.inf,
    }
    downs = {
        "linear_accel_mm_s2": limits.linear_accel / length if length > 0 else math.inf,
        "angular_accel_deg_s2": limits.angular_accel / angle if angle > 0 else math.inf,
    }
    rate_key = min(rates, key=rates.__getitem__)
    accel_key = min(ups, key=ups.__getitem__)
    return _Caps(rates[rate_key], rate_key, ups[accel_key], min(downs.values()), accel_key)


def _profile(shape: _Shape, caps: _Caps, duration: float | None) -> _Profile:
    """The trapezoid for these caps; with a blend, decelerating at the full rate only after the blend."""
    blend_end = max(shape.tau_lin, shape.tau_ang)
    if not shape.straight:
        # Only the blend moves (a replan to where the old path was heading): s(t) drives nothing, its caps are
        # infinite and a trapezoid would divide by zero. Any s from 0 to 1 will do; it lasts the blend.
        length = blend_end if duration is None else duration
        return _Profile(((0.0, 0.0, 1.0 / length, 0.0),), length)
    profile = _trapezoid(caps.rate, caps.accel_up, caps.accel_down, duration)
    if blend_end > 0.0 and profile.segments[2][0] < blend_end:
        profile = _trapezoid(caps.rate, caps.accel_up, caps.accel_up, duration)
    if profile.duration < blend_end:
        # The path must not end before the blend has: p(T) reaches the goal only once the blend's offset is
        # complete (b(τ) = D). A short replanned move, e.g. back to near where the old one was heading, is
        # stretched to the blend; only its cruise slows, so every bound above still holds.
        profile = _trapezoid(caps.rate, caps.accel_up, caps.accel_up, blend_end)
    return profile


def _minimum(shape: _Shape, caps: _Caps) -> float:
    fastest = _profile(shape, caps, None)
    return fastest.duration


def _check_duration(shape: _Shape, caps: _Caps, duration: float) -> None:
    minimum = _minimum(shape, caps)
    if duration >= minimum * (1.0 - _RTOL):
        return
    # Name the limit that binds at the requested duration: the accelerations if even a triangle at full
    # acceleration cannot make it, else the speed cap.
    blend_end = max(shape.tau_lin, shape.tau_ang)
    if duration < blend_end:
        # Fading out the current velocity within the limit takes longer than the requested duration.
        key = "linear_accel_mm_s2" if shape.tau_lin >= shape.tau_ang else "angular_accel_deg_s2"
        raise GoalTooFast(key, duration, minimum)
    down = caps.accel_down if blend_end == 0.0 else caps.accel_up
    h = 0.5 / caps.accel_up + 0.5 / down
    limit = caps.accel_key if duration * duration < 4.0 * h else caps.rate_key
    raise GoalTooFast(limit, duration, minimum)


def _shape(start: Pose, goal: Pose, limits: MotionLimits, v0: FloatArray, w0: FloatArray) -> _Shape:
    tau_lin = 3.0 * _norm(v0) / limits.linear_accel  # 2|v0|/τ = (2/3)·a_max
    tau_ang = 3.0 * _norm(w0) / limits.angular_accel
    dp = goal.position - start.position - v0 * (tau_lin / 3.0)
    c = _rotvec_between(start, goal) - w0 * (tau_ang / 3.0)
    # Below a picometre or a picoradian the motion is rounding, and its reciprocal (the path parameter's
    # rate cap) would overflow: treat it as none.
    if _norm(dp) < _NEGLIGIBLE:
        dp = np.zeros(3)
    if _norm(c) < _NEGLIGIBLE:
        c = np.zeros(3)
    return _Shape(start, goal, dp, c, v0, tau_lin, w0, tau_ang)
