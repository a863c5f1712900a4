"""Inverse kinematics: the closed form per arm, warm-started Newton–Raphson, and a vectorised batch check.

For arm i the platform joint W_i = P + M p_i is written in the arm's crank frame (u_i, v_i, z) about the
drive position D_i, giving (a, b, c). The rod end of the arm's chain must equal it:

    a = l1 cos θ1 + l2 cos(θ1 + θ2) cos θ3
    b =                  l2 sin θ3
    c = l1 sin θ1 + l2 sin(θ1 + θ2) cos θ3
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._errors import PoseError, UnreachablePose
from ._geometry import ARMS, Geometry
from ._pose import Pose, rotations_from_rpy
from ._types import BoolArray, FloatArray

__all__ = ["IKSolution", "inverse", "inverse_batch"]

_TWO_PI = 2.0 * math.pi
# Newton is only trusted near its seed; past this many iterations the closed form is cheaper anyway.
_MAX_NEWTON_ITERATIONS = 12


@dataclass(frozen=True, slots=True)
class IKSolution:
    """Result of :func:`inverse`.

    Attributes
    ----------
    drive_angles : ndarray, shape (6,)
        θ_i1 per arm, radians; 0 = crank level along u_i, positive lifts the crank tip.
    joints : ndarray, shape (6, 3)
        [θ_i1, θ_i2, θ_i3] per arm, radians: drive; rod relative to crank in the crank plane;
        rod out of the crank plane towards v_i.
    iterations : int
        Newton iterations used; 0 when the closed form was used.
    """

    drive_angles: FloatArray
    joints: FloatArray
    iterations: int


def _wrap(angle: FloatArray) -> FloatArray:
    wrapped: FloatArray = (angle + math.pi) % _TWO_PI - math.pi
    return wrapped


def _closed_form(
    geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray, out: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """The closed form on arrays of crank-plane coordinates (..., 6).

    From (a − l1 cos θ1)² + (c − l1 sin θ1)² = (l2 cos θ3)² = l2² − b²:
    a cos θ1 + c sin θ1 = K = (ρ² + l1² − l2² + b²) / (2 l1), with ρ = |(a, c)|, so
    θ1 = atan2(c, a) + branch · acos(K/ρ). Putting that θ1 into the rod's in-plane direction
    (a − l1 cos θ1, c − l1 sin θ1), seen from the crank, gives θ2 = atan2(−branch · √(ρ² − K²), K − l1)
    without evaluating cos θ1 and sin θ1.

    Returns
    -------
    joints : ndarray, shape (3, ...)
        [θ1 (unwrapped, in (−2π, 2π)), θ2, θ3]; θ1 is NaN where the arm cannot reach. Written into
        ``out`` if given (any array whose first axis has length 3, e.g. a strided view).
    ratio : ndarray, shape (...)
        K/ρ = cos(θ1 − atan2(c, a)); the arm reaches iff it is within [−1, 1] (NaN at ρ = 0).
    """
    l1, l2, branch = geometry.crank_length, geometry.rod_length, geometry.crank_branch
    rho_sq = a * a + c * c
    k = (rho_sq + b * b + (l1 * l1 - l2 * l2)) / (2.0 * l1)
    ratio: FloatArray = k / np.sqrt(rho_sq)
    joints = np.empty((3, *a.shape)) if out is None else out
    np.add(np.arctan2(c, a), branch * np.arccos(ratio), out=joints[0])
    # Clamped: at |K/ρ| = 1 exactly, rounding can leave ρ² − K² a hair below zero.
    np.arctan2(-branch * np.sqrt(np.maximum(rho_sq - k * k, 0.0)), k - l1, out=joints[1])
    np.arcsin(b / l2, out=joints[2])
    return joints, ratio


def _unreachable(geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray, theta1: FloatArray) -> None:
    """Raise UnreachablePose naming every arm that fails and why (the slow, rare path)."""
    l1, l2 = geometry.crank_length, geometry.rod_length
    rho = np.hypot(a, c)
    # The crank tip runs on a circle of radius l1 about D_i in the crank plane; the arm reaches iff the
    # rod length lies between the joint's nearest and farthest distance from that circle.
    nearest, farthest = np.hypot(rho - l1, b), np.hypot(rho + l1, b)
    lo, hi = geometry.drive_limits
    arms: list[int] = []
    reasons: list[str] = []
    for arm in range(ARMS):
        rod_mm = 1000.0 * l2[arm]
        if nearest[arm] > l2[arm]:
            reason = f"rod too short (needs {1000.0 * nearest[arm]:.1f} mm from crank tip circle, has {rod_mm:.1f} mm)"
        elif farthest[arm] < l2[arm]:
            reason = (f"rod too long (joint is at most {1000.0 * farthest[arm]:.1f} mm from crank tip circle, "
                      f"rod is {rod_mm:.1f} mm)")
        elif theta1[arm] > hi:
            reason = f"drive limit ({math.degrees(theta1[arm]):.1f}° > {math.degrees(hi):.1f}°)"
        elif theta1[arm] < lo:
            reason = f"drive limit ({math.degrees(theta1[arm]):.1f}° < {math.degrees(lo):.1f}°)"
        elif not math.isfinite(theta1[arm]):
            # |K/ρ| a rounding error beyond 1 at the very edge of the workspace.
            reason = "at the edge of its workspace (crank and rod aligned)"
        else:
            continue
        arms.append(arm)
        reasons.append(f"arm {arm}: {reason}")
    if arms:
        raise UnreachablePose(tuple(arms), tuple(reasons))


def _solve_closed(geometry: Geometry, abc: list[float]) -> IKSolution:
    """The closed form arm by arm in scalar math; ``abc`` is [a (6), b (6), c (6)]."""
    lo, hi = geometry._drive_limits_floats
    sqrt, atan2, acos, asin = math.sqrt, math.atan2, math.acos, math.asin
    flat: list[float] = []
    for a, b, c, (l1, l2, l1_sq_minus_l2_sq, two_l1, branch) in zip(
            abc[:ARMS], abc[ARMS:2 * ARMS], abc[2 * ARMS:], geometry._arm_floats, strict=True):
        # The closed form of `_closed_form`, one arm at a time.
        rho_sq = a * a + c * c
        k = (rho_sq + b * b + l1_sq_minus_l2_sq) / two_l1
        gap = rho_sq - k * k  # ρ² − K²: the arm reaches iff |K/ρ| ≤ 1
        if not gap >= 0.0 or rho_sq == 0.0:
            return _raise_unreachable(geometry, abc)
        theta1 = atan2(c, a) + branch * acos(k / sqrt(rho_sq))
        if not lo <= theta1 <= hi:
            theta1 = (theta1 + math.pi) % _TWO_PI - math.pi  # only here: inside the limits θ1 is in [−π, π]
            if not lo <= theta1 <= hi:
                return _raise_unreachable(geometry, abc)
        flat += (theta1, atan2(-branch * sqrt(gap), k - l1), asin(b / l2))
    joints = np.array(flat).reshape(ARMS, 3)
    return IKSolution(joints[:, 0], joints, 0)


def _raise_unreachable(geometry: Geometry, abc: list[float]) -> IKSolution:
    a, b, c = np.array(abc).reshape(3, ARMS)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta1 = _wrap(_closed_form(geometry, a, b, c)[0][0])
    _unreachable(geometry, a, b, c, theta1)
    raise AssertionError("an arm the closed form cannot solve must be unreachable")  # pragma: no cover


def _solve_newton(geometry: Geometry, abc: list[float], seed: list[list[float]], tol: float) -> IKSolution | None:
    """Newton–Raphson from ``seed`` on each arm's three equations; None when it must not be trusted.

    The Jacobian of (a, b, c) in (θ1, θ2, θ3) is block-triangular (b depends on θ3 alone), so each
    step solves for δθ3 first and then the 2×2 crank-plane block by Cramer's rule: the exact Newton
    step without a general 3×3 solve. The arms are independent, so each stops when it has converged.

    Newton converges quadratically here: after a step δ the error left is about K·δ² with K of order
    one (the equations' second over first derivatives, in radians). So an arm stops once δ² ≤ 1e-4·tol,
    which leaves at most ``tol`` for K up to 1e4, without spending one more step only to see it is tiny.
    """
    lo, hi = geometry._drive_limits_floats
    stop_sq = 1e-4 * tol
    cos, sin = math.cos, math.sin
    flat: list[float] = []
    most = 0
    for a, b, c, (t1, t2, t3), (l1, l2, _, _, branch) in zip(
            abc[:ARMS], abc[ARMS:2 * ARMS], abc[2 * ARMS:], seed, geometry._arm_floats, strict=True):
        for iteration in range(1, _MAX_NEWTON_ITERATIONS + 1):  # noqa: B007 (the count is kept below)
            c1, s1 = cos(t1), sin(t1)
            cs, ss = cos(t1 + t2), sin(t1 + t2)
            c3, s3 = cos(t3), sin(t3)
            projected = l2 * c3
            rod_b = l2 * s3
            sin2 = ss * c1 - cs * s1  # zero (ZeroDivisionError, caught by inverse) only at a singular step
            d3 = (b - rod_b) / projected
            # In-plane rod length after the δθ3 step (first order), so the 2×2 block sees its effect.
            in_plane = projected - rod_b * d3
            ra = l1 * c1 + cs * in_plane - a
            rc = l1 * s1 + ss * in_plane - c
            d1 = (ra * cs + rc * ss) / (-l1 * sin2)
            d2 = (s1 * rc + c1 * ra) / (projected * sin2) - d1
            t1 += d1
            t2 += d2
            t3 += d3
            # The squared step's norm bounds its largest component's square (and is cheaper than max/abs).
            step_sq = d1 * d1 + d2 * d2 + d3 * d3
            if step_sq <= stop_sq:
                break
            if not step_sq < 1.0:  # also catches NaN: far from the seed, let the closed form decide
                return None
        else:
            return None
        # Newton may land on the other crank branch or fold the rod (cos θ3 < 0): both satisfy the
        # equations but are not how the robot is built. The sign test is the closed form's branch choice.
        if branch * (c * c1 - a * s1) >= 0.0 or c3 <= 0.0 or not lo <= t1 <= hi:
            return None  # the closed form names the arm and the limit, if any
        most = max(most, iteration)
        flat += (t1, t2, t3)
    joints = np.array(flat).reshape(ARMS, 3)
    return IKSolution(joints[:, 0], joints, most)


def inverse(geometry: Geometry, pose: Pose, seed: Any = None, *, tol: float = 1e-12) -> IKSolution:
    """Joint angles of every arm for a platform pose.

    Parameters
    ----------
    geometry : Geometry
    pose : Pose
        Platform pose in the base frame U0.
    seed : array_like, shape (6, 3), optional
        Joints [θ_i1, θ_i2, θ_i3] (radians) of a nearby pose, typically the previous control tick's.
        With a seed, Newton–Raphson on each arm's three equations (arm by arm, in scalar math: on
        six elements that is faster than numpy) runs until the error left is below ``tol``; without
        one, the closed form is used. If Newton does not converge, or lands on a configuration the
        robot is not assembled in, the closed form is used.
    tol : float
        Newton tolerance, radians: the error Newton's result may have. Newton converges
        quadratically, so an arm stops once its step δ has δ² ≤ 1e-4·tol.

    Returns
    -------
    IKSolution
        Both methods agree to about ``tol``.

    Raises
    ------
    UnreachablePose
        If an arm cannot reach its platform joint (rod too short or too long) or its drive angle would
        leave ``geometry.drive_limits``; ``.arms`` (0-based) and ``.reasons`` say which and why.
    PoseError
        If ``seed`` does not have shape (6, 3).
    """
    abc: list[float] = (geometry._plane_map @ pose._flat + geometry._plane_offset).tolist()
    if seed is not None:
        seed_array = np.asarray(seed, dtype=np.float64)
        if seed_array.shape != (ARMS, 3):
            raise PoseError(f"seed must have shape ({ARMS}, 3), got {seed_array.shape}")
        try:
            solution = _solve_newton(geometry, abc, seed_array.tolist(), tol)
        except (ZeroDivisionError, OverflowError, ValueError):  # singular step, non-finite seed: not Newton's pose
            solution = None
        if solution is not None:
            return solution
    return _solve_closed(geometry, abc)


def inverse_batch(geometry: Geometry, xyzrpy: Any) -> tuple[FloatArray, BoolArray]:
    """Closed-form inverse kinematics for many poses at once, with reachability including drive limits.

    Parameters
    ----------
    geometry : Geometry
    xyzrpy : array_like, shape (N, 6)
        Poses as [x, y, z, roll, pitch, yaw], metres and radians, in U0.

    Returns
    -------
    joints : ndarray, shape (N, 6, 3)
        [θ_i1, θ_i2, θ_i3] per pose and arm, radians; NaN for an arm that cannot reach. An arm that
        reaches but passes a drive limit keeps its angles.
    reachable : ndarray of bool, shape (N,)
        True where every arm reaches and every drive angle is within the limits. To learn why a pose
        is not, call :func:`inverse` on it.

    Raises
    ------
    PoseError
        If ``xyzrpy`` does not have shape (N, 6) or is not finite.
    """
    poses = np.asarray(xyzrpy, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 6:
        raise PoseError(f"xyzrpy must have shape (N, 6), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise PoseError("xyzrpy must be finite")
    flat = np.empty((len(poses), 12))  # [M row-major, P] per pose, as Pose keeps it for inverse()
    flat[:, :9] = rotations_from_rpy(poses[:, 3:]).reshape(-1, 9)
    flat[:, 9:] = poses[:, :3]
    abc = flat @ geometry._plane_map.T + geometry._plane_offset
    a, b, c = abc[:, :ARMS], abc[:, ARMS:2 * ARMS], abc[:, 2 * ARMS:]
    joints = np.empty((len(poses), ARMS, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        _, ratio = _closed_form(geometry, a, b, c, out=np.moveaxis(joints, -1, 0))
        theta1 = joints[..., 0]
        # θ1 is in (−2π, 2π): one turn off at most.
        theta1 -= _TWO_PI * (theta1 > math.pi)
        theta1 += _TWO_PI * (theta1 < -math.pi)
        lo, hi = geometry._drive_limits_floats
        reachable = np.all((theta1 >= lo) & (theta1 <= hi), axis=1)  # NaN compares False
    joints[~(abs(ratio) <= 1.0)] = np.nan  # θ2 and θ3 can be finite for an arm that does not reach
    return joints, reachable
