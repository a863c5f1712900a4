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
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from kinematics import (
    Geometry,
    Pose,
    UnreachablePose,
    condition_numbers,
    inverse,
    inverse_displaced_conditioned,
)

__all__ = [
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

FloatArray = NDArray[np.float64]
RefusalCause = Literal["unreachable", "drive_limit", "singular"]

_POSE_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")
# Share of the acceleration budget given to the blend that fades out a replaced goal's velocity; the
# straight-line part gets the rest. 2/3 is what makes the speed bound in `plan` come out exact.
_BLEND_SHARE = 2.0 / 3.0
# Stretch attempts for the drive speed limit. Without a blend one attempt is exact; a blend is not a pure
# time scaling of the path, so it can take a few.
_DRIVE_STRETCH_ATTEMPTS = 6
# Relative slack on comparisons against limits, so that a profile built exactly at a limit is not refused
# for rounding.
_RTOL = 1e-9
_NEGLIGIBLE = 1e-12
# The most samples a path check takes: a trajectory longer than this many check steps (50 s at 5 ms) is sampled
# proportionally coarser. Its samples stay close in space (10 000 over the whole workspace are ~0.02 mm and 0.01°
# apart), and it moves slowly; without the cap a `duration` of days from the network would ask for gigabytes.
_MAX_CHECK_SAMPLES = 10_000


# ---------------------------------------------------------------------------------------------- errors


class TrajectoryError(ValueError):
    """Root of the errors raised while turning a goal into a trajectory."""


class InvalidLimits(TrajectoryError):
    """A motion limit in the configuration is unknown, not a number, not finite or not positive."""

    def __init__(self, key: str, value: object, why: str) -> None:
        super().__init__(f"motion limit {key!r} = {value!r}: {why}")
        self.key = key
        self.value = value


class InvalidGoal(TrajectoryError):
    """A goal (or start pose, twist, duration) component is NaN, infinite or otherwise unusable."""

    def __init__(self, field_name: str, value: object, why: str = "must be finite") -> None:
        super().__init__(f"{field_name} = {value!r}: {why}")
        self.field = field_name
        self.value = value


class GoalTooFast(TrajectoryError):
    """The requested duration is shorter than the fastest path that respects every limit.

    ``limit`` is the configuration key of the limit that binds (e.g. ``"linear_accel_mm_s2"``).
    """

    def __init__(self, limit: str, requested: float, minimum: float | None) -> None:
        fastest = "" if minimum is None else f" (fastest feasible {minimum:.3f} s)"
        super().__init__(f"duration {requested:.3f} s is too short{fastest}: {limit} binds")
        self.limit = limit
        self.requested = requested
        self.minimum = minimum


class PathRefused(TrajectoryError):
    """Some sample of the path fails the IK check; nothing moves.

    Attributes
    ----------
    error : "unreachable" | "drive_limit" | "singular"
    arms : 0-based indices of the arms at fault (empty for "singular")
    reasons : human-readable cause per arm, from `kinematics.UnreachablePose`, or the condition number
    at : fraction of the path (the path parameter, 0 at the start, 1 at the goal) of the first failing sample
    """

    def __init__(self, error: RefusalCause, arms: Sequence[int], reasons: Sequence[str], at: float) -> None:
        super().__init__(f"path refused ({error}) at {at:.3f} of the path: {'; '.join(reasons)}")
        self.error: RefusalCause = error
        self.arms = tuple(int(a) for a in arms)
        self.reasons = tuple(reasons)
        self.at = float(at)

    def detail(self) -> dict[str, Any]:
        """The REST refusal body's ``detail`` (JSON-serialisable)."""
        return {"error": self.error, "arms": list(self.arms), "reasons": list(self.reasons), "at": self.at}


# ---------------------------------------------------------------------------------------------- limits


_LIMIT_KEYS: dict[str, tuple[str, float]] = {
    # config key: (field, factor from config units to SI)
    "linear_speed_mm_s": ("linear_speed", 1e-3),
    "linear_accel_mm_s2": ("linear_accel", 1e-3),
    "angular_speed_deg_s": ("angular_speed", math.pi / 180.0),
    "angular_accel_deg_s2": ("angular_accel", math.pi / 180.0),
    "drive_speed_deg_s": ("drive_speed", math.pi / 180.0),
    "max_condition": ("max_condition", 1.0),
}
_FIELD_KEYS = {fname: key for key, (fname, _) in _LIMIT_KEYS.items()}


@dataclass(frozen=True, slots=True)
class MotionLimits:
    """Limits every planned path respects, in SI.

    Attributes
    ----------
    linear_speed : m/s, platform origin speed
    linear_accel : m/s²
    angular_speed : rad/s, platform angular speed (base frame)
    angular_accel : rad/s²
    drive_speed : rad/s, any drive angle's rate
    max_condition : bound on `kinematics.condition_number` along the path; poses beyond it count as singular
    """

    linear_speed: float = 0.100
    linear_accel: float = 0.500
    angular_speed: float = math.radians(90.0)
    angular_accel: float = math.radians(450.0)
    drive_speed: float = math.radians(300.0)
    # kinematics.condition_number is about 8 at home and below 20 over 90 % of the reachable workspace; it
    # passes 100 only within a fraction of a degree (or millimetre) of a rod-and-crank-aligned singularity.
    max_condition: float = 100.0

    def __post_init__(self) -> None:
        for fname, key in _FIELD_KEYS.items():
            value = getattr(self, fname)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise InvalidLimits(key, value, "must be a number")
            if not math.isfinite(value) or value <= 0.0:
                raise InvalidLimits(key, value, "must be positive and finite")

    @classmethod
    def from_config(cls, mapping: Mapping[str, Any]) -> MotionLimits:
        """Build from a config table in mm/s, mm/s², deg/s, deg/s² (missing keys keep their defaults).

        Raises
        ------
        InvalidLimits
            naming the key, for an unknown key or a value that is not a positive finite number.
        """
        values: dict[str, float] = {}
        for key, raw in mapping.items():
            if key not in _LIMIT_KEYS:
                raise InvalidLimits(key, raw, f"unknown key (known: {', '.join(_LIMIT_KEYS)})")
            if not isinstance(raw, int | float) or isinstance(raw, bool):
                raise InvalidLimits(key, raw, "must be a number")
            if not math.isfinite(raw) or raw <= 0.0:
                raise InvalidLimits(key, raw, "must be positive and finite")
            fname, factor = _LIMIT_KEYS[key]
            values[fname] = float(raw) * factor
        return cls(**values)

    def to_config(self) -> dict[str, float]:
        """The inverse of `from_config`: config units (mm/s, deg/s, …)."""
        return {key: getattr(self, fname) / factor for key, (fname, factor) in _LIMIT_KEYS.items()}


# ---------------------------------------------------------------------------------------------- values


@dataclass(frozen=True, slots=True)
class Twist:
    """Platform velocity in the base frame: ``linear`` (3,) m/s of its origin, ``angular`` (3,) rad/s."""

    linear: FloatArray
    angular: FloatArray

    @classmethod
    def zero(cls) -> Twist:
        """At rest."""
        return cls(np.zeros(3), np.zeros(3))

    def is_zero(self) -> bool:
        """True when both parts are exactly zero."""
        return not (np.any(self.linear) or np.any(self.angular))


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """The commanded pose and twist at one instant; ``done`` once the trajectory has ended (then holding)."""

    pose: Pose
    twist: Twist
    done: bool


@dataclass(frozen=True, slots=True)
class _Profile:
    """Normalised path parameter s(t) as consecutive constant-acceleration segments.

    ``segments`` holds ``(t0, s0, sdot0, sddot)`` per segment, in start-time order; the last one ends at
    ``duration`` with s = 1.
    """

    segments: tuple[tuple[float, float, float, float], ...]
    duration: float

    def at(self, t: float) -> tuple[float, float, float]:
        """s, ds/dt, d²s/dt² at ``t`` (0 <= t <= duration)."""
        t0, s0, v0, a = self.segments[0]
        for seg in self.segments[1:]:
            if t < seg[0]:
                break
            t0, s0, v0, a = seg
        dt = t - t0
        return s0 + v0 * dt + 0.5 * a * dt * dt, v0 + a * dt, a

    def at_many(self, times: FloatArray) -> FloatArray:
        """s at each of ``times`` (N,) (0 <= t <= duration), vectorised: what `at` gives one by one."""
        segments = np.array(self.segments)
        # The segment of t is the last one starting at or before it, as in `at`.
        index = np.maximum(np.searchsorted(segments[:, 0], times, side="right") - 1, 0)
        t0, s0, v0, a = segments[index].T
        dt = times - t0
        s: FloatArray = s0 + v0 * dt + 0.5 * a * dt * dt
        return s

    def peak_rate(self) -> float:
        """Largest ds/dt over the profile."""
        return max(max(abs(v0), abs(v0 + a * (self._end(i) - t0)))
                   for i, (t0, _, v0, a) in enumerate(self.segments))

    def _end(self, i: int) -> float:
        return self.segments[i + 1][0] if i + 1 < len(self.segments) else self.duration


def _trapezoid(rate_cap: float, accel_up: float, accel_down: float, duration: float | None) -> _Profile:
    """Rest-to-rest profile from s = 0 to 1: accelerate, cruise, decelerate.

    The fastest profile when ``duration`` is None; otherwise the one lasting ``duration`` that keeps the
    accelerations at their caps and cruises slower. The caller checks ``duration`` is feasible.
    """
    h = 0.5 / accel_up + 0.5 / accel_down  # distance covered per (cruise rate)² while speeding up and down
    if duration is None:
        rate = min(rate_cap, 1.0 / math.sqrt(h))
    else:
        # Smaller root of h·v² − T·v + 1 = 0, in the form that does not cancel.
        rate = 2.0 / (duration + math.sqrt(max(duration * duration - 4.0 * h, 0.0)))
    t1 = rate / accel_up
    s1 = 0.5 * rate * t1
    cruise = max((1.0 - rate * rate * h) / rate, 0.0)
    t2 = t1 + cruise
    s2 = s1 + rate * cruise
    total = t2 + rate / accel_down
    return _Profile(((0.0, 0.0, 0.0, accel_up), (t1, s1, rate, 0.0), (t2, s2, rate, -accel_down)), total)


# ---------------------------------------------------------------------------------------------- trajectory


@dataclass(frozen=True, slots=True)
class Trajectory:
    """A planned, checked path: ``sample(t)`` is the commanded pose and twist ``t`` seconds after the start.

    Position:  p(t) = p0 + s(t)·dp + b_lin(t)
    Rotation:  R(t) = Exp(s(t)·c + b_ang(t))·R0   (rotation vectors in the base frame)

    with s(t) the profile and b the blend terms of `plan` (zero unless it replaced a moving goal).
    """

    start: Pose
    goal: Pose
    duration: float
    _profile: _Profile = field(repr=False, compare=False)
    _p0: tuple[float, float, float] = field(repr=False, compare=False)
    _dp: tuple[float, float, float] = field(repr=False, compare=False)
    _r0: FloatArray = field(repr=False, compare=False)
    _c: tuple[float, float, float] = field(repr=False, compare=False)
    _lin_blend: tuple[float, float, float, float] = field(repr=False, compare=False)  # v0 (3), tau
    _ang_blend: tuple[float, float, float, float] = field(repr=False, compare=False)  # w0 (3), tau
    _final: TrajectorySample = field(repr=False, compare=False)

    def sample(self, t: float) -> TrajectorySample:
        """Commanded pose and twist at ``t`` seconds since the start (clamped to [0, duration]).

        At and after the end: the goal, zero twist, ``done=True``.
        """
        if t >= self.duration:
            return self._final
        t = max(t, 0.0)
        s, sd, _ = self._profile.at(t)
        position, lin = self._linear(t, s, sd)
        c, cd = self._rotvec(t, s, sd)
        rotation, ang = _exp_and_rate(c, cd)
        twist = Twist(np.array(lin), np.array(ang))
        return TrajectorySample(_pose(position, rotation @ self._r0), twist, False)

    def path_parameter(self, t: float) -> float:
        """s(t): the fraction of the straight-line path covered at ``t`` (0..1)."""
        if t >= self.duration:
            return 1.0
        return self._profile.at(max(t, 0.0))[0]

    def _moves(self, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """At ``times`` (N,), each in [0, duration]: the translations (N, 3) and base-frame rotation vectors (N, 3)
        that take the start pose to the path's, and the path parameters (N,); what `sample` and `path_parameter`
        give one time at a time, in the form `kinematics.inverse_displaced_conditioned` checks."""
        s = self._profile.at_many(times)
        lin_blend = _blend_many(times, self._lin_blend[3])
        ang_blend = _blend_many(times, self._ang_blend[3])
        translations = np.outer(s, self._dp) + np.outer(lin_blend, self._lin_blend[:3])
        rotvecs = np.outer(s, self._c) + np.outer(ang_blend, self._ang_blend[:3])
        return translations, rotvecs, s

    def _linear(self, t: float, s: float, sd: float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        (px, py, pz), (dx, dy, dz) = self._p0, self._dp
        vx, vy, vz, tau = self._lin_blend
        bb, bd = _blend(t, tau)
        position = (px + s * dx + bb * vx, py + s * dy + bb * vy, pz + s * dz + bb * vz)
        return position, (sd * dx + bd * vx, sd * dy + bd * vy, sd * dz + bd * vz)

    def _rotvec(self, t: float, s: float, sd: float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        cx, cy, cz = self._c
        wx, wy, wz, tau = self._ang_blend
        bb, bd = _blend(t, tau)
        return ((s * cx + bb * wx, s * cy + bb * wy, s * cz + bb * wz),
                (sd * cx + bd * wx, sd * cy + bd * wy, sd * cz + bd * wz))


def _blend(t: float, tau: float) -> tuple[float, float]:
    """Blend shape b(t)/v0 and b'(t)/v0 for b(t) = v0·τ·ψ(t/τ), ψ(u) = u − u² + u³/3 on [0, 1], 1/3 after.

    ψ'(u) = (1 − u)²: starts at 1 (the old velocity), decays monotonically to 0 with zero slope, so the
    blend's velocity is continuous and its acceleration is too at u = 1.
    """
    if tau <= 0.0:
        return 0.0, 0.0
    if t >= tau:
        return tau / 3.0, 0.0
    u = t / tau
    w = 1.0 - u
    return tau * (u - u * u + u * u * u / 3.0), w * w


def _blend_many(times: FloatArray, tau: float) -> FloatArray:
    """b(t)/v0 of `_blend` at each of ``times`` (N,)."""
    if tau <= 0.0:
        return np.zeros(len(times))
    u = np.minimum(times / tau, 1.0)  # ψ(1) = 1/3: the blend's offset is complete from τ on
    blend: FloatArray = tau * (u - u * u + u * u * u / 3.0)
    return blend


def _exp_and_rate(c: tuple[float, float, float], cd: Sequence[float]) -> tuple[FloatArray, tuple[float, ...]]:
    """Rotation matrix Exp(c) and the base-frame angular velocity J_l(c)·ċ of R(t) = Exp(c(t))·R0.

    Hand-written Rodrigues because this runs every control tick and a scipy Rotation per call costs more than
    the whole budget; scipy is used everywhere else.
    """
    cx, cy, cz = c
    ax, ay, az = cd
    theta2 = cx * cx + cy * cy + cz * cz
    if theta2 < 1e-24:
        return np.eye(3), (ax, ay, az)
    theta = math.sqrt(theta2)
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    a = sin_t / theta
    b = (1.0 - cos_t) / theta2
    xx, yy, zz, xy, xz, yz = cx * cx, cy * cy, cz * cz, cx * cy, cx * cz, cy * cz
    rot = np.array([
        [1.0 - b * (yy + zz), b * xy - a * cz, b * xz + a * cy],
        [b * xy + a * cz, 1.0 - b * (xx + zz), b * yz - a * cx],
        [b * xz - a * cy, b * yz + a * cx, 1.0 - b * (xx + yy)],
    ])
    # Left Jacobian of SO(3): ω = ċ + b·(c × ċ) + e·(c × (c × ċ)), e = (θ − sin θ)/θ³.
    e = (theta - sin_t) / (theta2 * theta)
    kx, ky, kz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    mx, my, mz = cy * kz - cz * ky, cz * kx - cx * kz, cx * ky - cy * kx
    return rot, (ax + b * kx + e * mx, ay + b * ky + e * my, az + b * kz + e * mz)


def _pose(position: Sequence[float], rotation: FloatArray) -> Pose:
    # R = Rz(yaw)·Ry(pitch)·Rx(roll) read back by hand: two atan2 and an asin are cheaper per tick than a
    # scipy Rotation.
    pitch = -math.asin(max(-1.0, min(1.0, float(rotation[2, 0]))))
    roll = math.atan2(float(rotation[2, 1]), float(rotation[2, 2]))
    yaw = math.atan2(float(rotation[1, 0]), float(rotation[0, 0]))
    return Pose.from_xyzrpy(position[0], position[1], position[2], roll, pitch, yaw)


# ---------------------------------------------------------------------------------------------- planning


def _finite(values: ArrayLike, names: Sequence[str], prefix: str) -> FloatArray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    for name, value in zip(names, array.tolist(), strict=True):
        if not math.isfinite(value):
            raise InvalidGoal(f"{prefix}.{name}", value)
    return array


def pose_from_xyzrpy(xyzrpy: ArrayLike, *, name: str = "goal") -> Pose:
    """Pose from ``[x, y, z, roll, pitch, yaw]`` (6,), metres and radians, for goals from outside.

    Raises
    ------
    InvalidGoal
        Not 6 numbers, or a NaN or infinite component, naming it (``"goal.pitch"``).
    """
    try:
        raw = np.asarray(xyzrpy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidGoal(name, xyzrpy, "must be 6 numbers: x, y, z, roll, pitch, yaw") from exc
    if raw.shape != (6,):
        raise InvalidGoal(name, xyzrpy, "must be 6 numbers: x, y, z, roll, pitch, yaw")
    values = _finite(raw, _POSE_FIELDS, name).tolist()
    return Pose.from_xyzrpy(*values)


def _check_pose(pose: Pose, prefix: str) -> FloatArray:
    return _finite(pose.xyzrpy(), _POSE_FIELDS, prefix)


def _rotvec_between(start: Pose, goal: Pose) -> FloatArray:
    """Rotation vector (3,) in the base frame taking start's orientation to goal's: R1 = Exp(c)·R0."""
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
            _p0=_triple(self.start.position),
            _dp=_triple(self.dp),
            _r0=np.array(self.start.rotation),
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
        A goal equal to the start (at rest) gives a zero-length trajectory, done at once.

    Raises
    ------
    InvalidGoal
        A NaN or infinite component, naming it (``"goal.z"``), or a non-positive duration or check_step.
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
        return shape.trajectory(_Profile(((0.0, 0.0, 0.0, 0.0),), 0.0))

    drive_rate_cap = math.inf
    for _ in range(_DRIVE_STRETCH_ATTEMPTS):
        caps = _caps(shape, limits, drive_rate_cap)
        if duration is not None:
            _check_duration(shape, caps, duration)
        profile = _profile(shape, caps, duration)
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


def _sample_times(duration: float, step: float) -> FloatArray:
    count = min(max(math.ceil(duration / step), 1), _MAX_CHECK_SAMPLES)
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


# ------------------------------------------------------------------------------------------- stop, relative


def stop_trajectory(start: Pose, twist: Twist, limits: MotionLimits) -> Trajectory:
    """A controlled stop: decelerate along the current velocity to rest, then hold.

    Linear and angular velocity ramp down together, v(t) = v0·(1 − t/T), ω(t) = ω0·(1 − t/T), with
    T = max(|v0|/a_max, |ω0|/α_max), so neither deceleration exceeds its limit and the platform stays on the
    line (and rotation axis) it was moving along: a stop issued on a planned straight-line path ends on that
    path, no farther than its goal, because the plan never decelerates harder than the limits.

    Raises
    ------
    InvalidGoal
        A NaN or infinite component in ``start`` or ``twist``.
    """
    _check_pose(start, "start")
    v0 = _finite(twist.linear, ("x", "y", "z"), "twist.linear")
    w0 = _finite(twist.angular, ("x", "y", "z"), "twist.angular")
    duration = max(_norm(v0) / limits.linear_accel,
                   _norm(w0) / limits.angular_accel)
    zero = np.zeros(3)
    if duration == 0.0:
        return _Shape(start, start, zero, zero, zero, 0.0, zero, 0.0).trajectory(
            _Profile(((0.0, 0.0, 0.0, 0.0),), 0.0))
    dp = v0 * (0.5 * duration)
    c = w0 * (0.5 * duration)
    rotation = Rotation.from_rotvec(c).as_matrix() @ start.rotation
    goal = Pose.from_rotation_matrix(start.position + dp, rotation)
    # s(t) = 2t/T − t²/T²: ṡ(0)·dp = v0, ṡ(T) = 0, s(T) = 1.
    profile = _Profile(((0.0, 0.0, 2.0 / duration, -2.0 / (duration * duration)),), duration)
    return _Shape(start, goal, dp, c, zero, 0.0, zero, 0.0).trajectory(profile)


def compose_relative(current_goal: Pose, delta_xyzrpy: ArrayLike) -> Pose:
    """The goal of a ``relative: true`` move: ``delta_xyzrpy`` (6,) applied to ``current_goal``.

    Translation adds in the base frame: p = p_current + (dx, dy, dz) (metres). Rotation composes on the
    left, in the base frame: R = R_delta·R_current with R_delta = Rz(dyaw)·Ry(dpitch)·Rx(droll) (radians),
    i.e. the delta turns the platform about the fixed base axes. For a delta about one axis only this adds
    to the matching angle when the current orientation is level; in general the new roll/pitch/yaw are not
    the sums.

    Raises
    ------
    InvalidGoal
        ``delta_xyzrpy`` is not 6 finite numbers (the field is named, e.g. ``"delta.pitch"``).
    """
    delta = pose_from_xyzrpy(delta_xyzrpy, name="delta")
    r_delta = delta.rotation
    return Pose.from_rotation_matrix(current_goal.position + delta.position, r_delta @ current_goal.rotation)
