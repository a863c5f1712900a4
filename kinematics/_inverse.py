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


def _crank_plane(geometry: Geometry, joints_base: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(a, b, c): platform joints (..., 6, 3) in U0, relative to D_i along u_i, v_i and z."""
    rel = joints_base - geometry.drive_positions
    x, y, z = rel[..., 0], rel[..., 1], rel[..., 2]
    u, v = geometry.crank_u, geometry.crank_v
    return x * u[:, 0] + y * u[:, 1], x * v[:, 0] + y * v[:, 1], z


def _cosine_ratio(geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """K/ρ of the closed form: cos(θ1 − atan2(c, a)); the arm reaches iff it is within [−1, 1].

    From (a − l1 cos θ1)² + (c − l1 sin θ1)² = (l2 cos θ3)² = l2² − b²:
    a cos θ1 + c sin θ1 = K = (ρ² + l1² − l2² + b²) / (2 l1), with ρ = |(a, c)|.
    """
    l1, l2 = geometry.crank_length, geometry.rod_length
    rho_sq = a * a + c * c
    ratio: FloatArray = (rho_sq + b * b + (l1 * l1 - l2 * l2)) / ((2.0 * l1) * np.sqrt(rho_sq))
    return ratio


def _closed_form(
    geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray, ratio: FloatArray
) -> FloatArray:
    """[θ1 (unwrapped, in (−2π, 2π)), θ2, θ3], shape (3, ...) from the crank-plane coordinates (...);
    NaN where |ratio| > 1."""
    joints = np.empty((3, *a.shape))
    np.arcsin(b / geometry.rod_length, out=joints[2])
    theta1 = np.add(np.arctan2(c, a), geometry.crank_branch * np.arccos(ratio), out=joints[0])
    c1, s1 = np.cos(theta1), np.sin(theta1)
    # The rod's direction rotated into the crank's own frame: its angle is θ2, already in (−π, π].
    np.arctan2(c1 * c - s1 * a, c1 * a + s1 * c - geometry.crank_length, out=joints[1])
    return joints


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


def _solve_closed(geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray) -> IKSolution:
    ratio = _cosine_ratio(geometry, a, b, c)
    if abs(ratio).max() > 1.0:  # NaN too: only at ρ = 0, a joint on the drive axis
        with np.errstate(invalid="ignore"):
            theta1 = _wrap(_closed_form(geometry, a, b, c, ratio)[0])
        _unreachable(geometry, a, b, c, theta1)
    joints = _closed_form(geometry, a, b, c, ratio)
    theta1 = joints[0]
    lo, hi = geometry._drive_limits_floats
    if theta1.min() < lo or theta1.max() > hi:
        theta1[:] = _wrap(theta1)  # only here: inside the limits θ1 is already in [−π, π]
        if theta1.min() < lo or theta1.max() > hi:
            _unreachable(geometry, a, b, c, theta1)
    return IKSolution(theta1, joints.T, 0)


def _solve_newton(
    geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray, seed: FloatArray, tol: float
) -> IKSolution | None:
    """Newton–Raphson from ``seed`` on all six arms at once; None when it must not be trusted.

    The Jacobian of (a, b, c) in (θ1, θ2, θ3) is block-triangular (b depends on θ3 alone), so each
    step solves for δθ3 first and then the 2×2 crank-plane block by Cramer's rule: the exact Newton
    step without a general 3×3 solve. Written for few numpy calls: this runs every control tick.
    """
    l1, l2 = geometry.crank_length, geometry.rod_length
    theta = seed.T.copy()  # rows θ1, θ2, θ3, each a (6,) vector over the arms
    angles = np.empty_like(theta)
    step = np.empty_like(theta)
    iterations = 0
    while True:
        if iterations == _MAX_NEWTON_ITERATIONS:
            return None
        iterations += 1
        np.copyto(angles, theta)
        angles[1] += theta[0]  # θ1 + θ2: the rod's angle in the crank plane
        c1, cs, c3 = np.cos(angles)
        s1, ss, s3 = np.sin(angles)
        projected = l2 * c3
        rod_b = l2 * s3
        np.divide(b - rod_b, projected, out=step[2])
        # In-plane rod length after the δθ3 step (first order), so the 2×2 block sees its effect.
        in_plane = projected - rod_b * step[2]
        ra = l1 * c1 + cs * in_plane - a
        rc = l1 * s1 + ss * in_plane - c
        sin2 = ss * c1 - cs * s1
        np.divide(ra * cs + rc * ss, -l1 * sin2, out=step[0])
        np.subtract((s1 * rc + c1 * ra) / (projected * sin2), step[0], out=step[1])
        theta += step
        largest = abs(step).max()
        if largest <= tol:
            break
        if not largest < 1.0:  # also catches NaN: a singular step, let the closed form decide
            return None
    # Newton may land on the other crank branch or fold the rod (cos θ3 < 0): both satisfy the
    # equations but are not how the robot is built. The sign test is the closed form's branch choice.
    if (geometry.crank_branch * (c * c1 - a * s1)).max() >= 0.0 or c3.min() <= 0.0:
        return None
    theta1 = theta[0]
    lo, hi = geometry._drive_limits_floats
    if theta1.min() < lo or theta1.max() > hi:
        return None  # the closed form names the arm and the limit
    return IKSolution(theta1, theta.T, iterations)


def inverse(geometry: Geometry, pose: Pose, seed: Any = None, *, tol: float = 1e-12) -> IKSolution:
    """Joint angles of every arm for a platform pose.

    Parameters
    ----------
    geometry : Geometry
    pose : Pose
        Platform pose in the base frame U0.
    seed : array_like, shape (6, 3), optional
        Joints [θ_i1, θ_i2, θ_i3] (radians) of a nearby pose, typically the previous control tick's.
        With a seed, Newton–Raphson on each arm's three equations (vectorised over the arms) runs
        until its step is at most ``tol``; without one, the closed form is used. If Newton does not
        converge, or lands on a configuration the robot is not assembled in, the closed form is used.
    tol : float
        Newton step tolerance, radians.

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
    a, b, c = (geometry._plane_map @ pose._flat + geometry._plane_offset).reshape(3, ARMS)
    if seed is not None:
        seed_array = np.asarray(seed, dtype=np.float64)
        if seed_array.shape != (ARMS, 3):
            raise PoseError(f"seed must have shape ({ARMS}, 3), got {seed_array.shape}")
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            solution = _solve_newton(geometry, a, b, c, seed_array, tol)
        if solution is not None:
            return solution
    return _solve_closed(geometry, a, b, c)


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
    rotations = rotations_from_rpy(poses[:, 3:])
    joints_base = np.einsum("nij,kj->nki", rotations, geometry.platform_joints) + poses[:, None, :3]
    a, b, c = _crank_plane(geometry, joints_base)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = _cosine_ratio(geometry, a, b, c)
        joints = np.moveaxis(_closed_form(geometry, a, b, c, ratio), 0, -1)  # (N, 6, 3), a view
        theta1 = joints[..., 0]
        theta1[:] = _wrap(theta1)
        lo, hi = geometry._drive_limits_floats
        reachable = np.all((theta1 >= lo) & (theta1 <= hi), axis=1)  # NaN compares False
    joints = np.ascontiguousarray(joints)
    joints[~(abs(ratio) <= 1.0)] = np.nan  # θ3 alone can be finite for an arm that does not reach
    return joints, reachable
