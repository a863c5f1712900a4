"""A planned trajectory (`Trajectory`) and what it commands at one instant (`TrajectorySample`).

The control core calls `Trajectory.sample` every tick: it is written out by hand in floats (the profile, the
blends, the angular rate; the pose itself by `Pose.moved`) because a scipy `Rotation` per call would cost more than
the tick's budget.
`Trajectory._moves` is the vectorised form the planner's whole-path check uses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinematics import Pose
from service.trajectory.limits import Twist
from service.trajectory.profile import _blend, _blend_many, _Profile

__all__ = ["Trajectory", "TrajectorySample"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class TrajectorySample:
    """The commanded pose and twist at one instant; ``done`` once the trajectory has ended (then holding)."""

    pose: Pose
    twist: Twist
    done: bool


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
    _dp: tuple[float, float, float] = field(repr=False, compare=False)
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
        displacement, lin = self._linear(t, s, sd)
        c, cd = self._rotvec(t, s, sd)
        twist = Twist(np.array(lin), np.array(_rate(c, cd)))
        return TrajectorySample(self.start.moved(displacement, c), twist, False)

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
        """The displacement from the start position at ``t`` and its rate."""
        dx, dy, dz = self._dp
        vx, vy, vz, tau = self._lin_blend
        bb, bd = _blend(t, tau)
        displacement = (s * dx + bb * vx, s * dy + bb * vy, s * dz + bb * vz)
        return displacement, (sd * dx + bd * vx, sd * dy + bd * vy, sd * dz + bd * vz)

    def _rotvec(self, t: float, s: float, sd: float) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        cx, cy, cz = self._c
        wx, wy, wz, tau = self._ang_blend
        bb, bd = _blend(t, tau)
        return ((s * cx + bb * wx, s * cy + bb * wy, s * cz + bb * wz),
                (sd * cx + bd * wx, sd * cy + bd * wy, sd * cz + bd * wz))



def _rate(c: tuple[float, float, float], cd: Sequence[float]) -> tuple[float, float, float]:
    """The base-frame angular velocity J_l(c)·ċ of R(t) = Exp(c(t))·R0 (`Pose.moved` makes Exp(c)·R0 itself).

    Written out in floats because this runs every control tick; scipy is used everywhere else.
    """
    cx, cy, cz = c
    ax, ay, az = cd
    theta2 = cx * cx + cy * cy + cz * cz
    if theta2 < 1e-24:
        return ax, ay, az
    theta = math.sqrt(theta2)
    sin_t = math.sin(theta)
    b = (1.0 - math.cos(theta)) / theta2
    # Left Jacobian of SO(3): ω = ċ + b·(c × ċ) + e·(c × (c × ċ)), e = (θ − sin θ)/θ³.
    e = (theta - sin_t) / (theta2 * theta)
    kx, ky, kz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    mx, my, mz = cy * kz - cz * ky, cz * kx - cx * kz, cx * ky - cy * kx
    return ax + b * kx + e * mx, ay + b * ky + e * my, az + b * kz + e * mz
