"""A planned trajectory (`Trajectory`) and what it commands at one instant (`TrajectorySample`).

The control core calls `Trajectory.sample` every tick: it is written out by hand in floats (Rodrigues, the
roll/pitch/yaw read-back) because a scipy `Rotation` per call would cost more than the tick's budget.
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
