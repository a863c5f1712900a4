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
from scipy.spatial.transform import Rotation

from ._errors import PoseError, UnreachablePose
from ._geometry import ARMS, Geometry
from ._pose import Pose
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


def _closed_form(
    geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Joint angles θ1, θ2, θ3 (..., 6) and, per arm, the nearest and farthest crank-tip distances.

    The crank tip runs on a circle of radius l1 about D_i in the crank plane; the arm reaches iff the
    rod length lies between the joint's nearest and farthest distance from that circle. Arms that do
    not reach get NaN angles.
    """
    l1, l2 = geometry.crank_length, geometry.rod_length
    rho = np.hypot(a, c)
    nearest = np.hypot(rho - l1, b)
    farthest = np.hypot(rho + l1, b)
    reach = (nearest <= l2) & (farthest >= l2)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta3 = np.arcsin(b / l2)
        projected_sq = l2 * l2 - b * b
        k = (rho * rho + l1 * l1 - projected_sq) / (2.0 * l1)
        # Clip only rounding at the workspace boundary; unreachable arms are masked to NaN below.
        ratio = np.clip(k / np.maximum(rho, 1e-300), -1.0, 1.0)
        theta1 = _wrap(np.arctan2(c, a) + geometry.crank_branch * np.arccos(ratio))
        theta2 = _wrap(np.arctan2(c - l1 * np.sin(theta1), a - l1 * np.cos(theta1)) - theta1)
    nan = ~reach
    theta1[nan] = theta2[nan] = theta3[nan] = np.nan
    return theta1, theta2, theta3, nearest, farthest


def _unreachable(geometry: Geometry, theta1: FloatArray, nearest: FloatArray, farthest: FloatArray) -> None:
    arms: list[int] = []
    reasons: list[str] = []
    lo, hi = geometry.drive_limits
    for arm in range(ARMS):
        rod_mm = 1000.0 * geometry.rod_length[arm]
        if nearest[arm] > geometry.rod_length[arm]:
            reason = (f"rod too short (needs {1000.0 * nearest[arm]:.1f} mm from crank tip circle, "
                      f"has {rod_mm:.1f} mm)")
        elif farthest[arm] < geometry.rod_length[arm]:
            reason = (f"rod too long (joint is at most {1000.0 * farthest[arm]:.1f} mm from crank tip "
                      f"circle, rod is {rod_mm:.1f} mm)")
        elif theta1[arm] > hi:
            reason = f"drive limit ({math.degrees(theta1[arm]):.1f}° > {math.degrees(hi):.1f}°)"
        elif theta1[arm] < lo:
            reason = f"drive limit ({math.degrees(theta1[arm]):.1f}° < {math.degrees(lo):.1f}°)"
        else:
            continue
        arms.append(arm)
        reasons.append(f"arm {arm}: {reason}")
    if arms:
        raise UnreachablePose(tuple(arms), tuple(reasons))


def _solve_closed(geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray) -> IKSolution:
    theta1, theta2, theta3, nearest, farthest = _closed_form(geometry, a, b, c)
    lo, hi = geometry.drive_limits
    if not (np.all(nearest <= geometry.rod_length) and np.all(farthest >= geometry.rod_length)
            and theta1.min() >= lo and theta1.max() <= hi):
        _unreachable(geometry, theta1, nearest, farthest)
    joints = np.column_stack((theta1, theta2, theta3))
    return IKSolution(joints[:, 0].copy(), joints, 0)


def _solve_newton(
    geometry: Geometry, a: FloatArray, b: FloatArray, c: FloatArray, seed: FloatArray, tol: float
) -> IKSolution | None:
    """Newton–Raphson from ``seed`` on all six arms at once; None when it must not be trusted.

    The Jacobian of (a, b, c) in (θ1, θ2, θ3) is block-triangular (b depends on θ3 alone), so each
    step solves for δθ3 first and then the 2×2 crank-plane block by Cramer's rule: the exact Newton
    step without a general 3×3 solve.
    """
    l1, l2 = geometry.crank_length, geometry.rod_length
    theta = seed.T.copy()  # rows θ1, θ2, θ3: each row a (6,) vector over the arms
    angles = np.empty_like(theta)
    for iteration in range(1, _MAX_NEWTON_ITERATIONS + 1):
        np.copyto(angles, theta)
        angles[1] += theta[0]  # θ1 + θ2, the rod's angle in the crank plane
        cos, sin = np.cos(angles), np.sin(angles)
        c1, cs, c3 = cos
        s1, ss, s3 = sin
        projected = l2 * c3
        d3 = (b - l2 * s3) / projected
        t = l2 * s3 * d3
        ra = l1 * c1 + projected * cs - a - cs * t
        rc = l1 * s1 + projected * ss - c - ss * t
        sin2 = ss * c1 - cs * s1
        d1 = -(ra * cs + rc * ss) / (l1 * sin2)
        ds = (s1 * rc + c1 * ra) / (projected * sin2)
        theta[0] += d1
        theta[1] += ds - d1
        theta[2] += d3
        step = max(abs(d1).max(), abs(ds - d1).max(), abs(d3).max())
        if step <= tol:
            break
        if not step < 1.0:  # also catches NaN: a singular step, let the closed form decide
            return None
    else:
        return None
    # Newton may land on the other crank branch or fold the rod (cos θ3 < 0): both satisfy the
    # equations but are not how the robot is built. The sign test is the closed form's branch choice.
    c1, s1 = np.cos(theta[0]), np.sin(theta[0])
    if np.any(geometry.crank_branch * (c * c1 - a * s1) >= 0.0) or np.any(np.cos(theta[2]) <= 0.0):
        return None
    lo, hi = geometry.drive_limits
    if theta[0].min() < lo or theta[0].max() > hi:
        return None  # the closed form names the arm and the limit
    joints = theta.T.copy()
    return IKSolution(joints[:, 0].copy(), joints, iteration)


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
    joints_base = geometry.platform_joints @ pose.rotation.T + pose.position
    a, b, c = _crank_plane(geometry, joints_base)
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
    rotations = Rotation.from_euler("xyz", poses[:, 3:]).as_matrix() if len(poses) else np.empty((0, 3, 3))
    joints_base = np.einsum("nij,kj->nki", rotations, geometry.platform_joints) + poses[:, None, :3]
    a, b, c = _crank_plane(geometry, joints_base)
    theta1, theta2, theta3, _, _ = _closed_form(geometry, a, b, c)
    lo, hi = geometry.drive_limits
    with np.errstate(invalid="ignore"):
        reachable = np.all((theta1 >= lo) & (theta1 <= hi), axis=1)  # NaN compares False
    return np.stack((theta1, theta2, theta3), axis=-1), reachable
