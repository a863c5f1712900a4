"""Inverse kinematics: the closed form per arm, warm-started Newton–Raphson, and a vectorised batch check.

For arm i the platform joint W_i = P + M p_i is written in the arm's crank frame (u_i, v_i, z) about the
drive position D_i, giving (a, b, c). The rod end of the arm's chain must equal it:

    a = l1 cos θ1 + l2 cos(θ1 + θ2) cos θ3
    b =                  l2 sin θ3
    c = l1 sin θ1 + l2 sin(θ1 + θ2) cos θ3

The solvers themselves are compiled (``_compiled``); this module checks arguments and names failures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from ._errors import PoseError, UnreachablePose, format_apart
from ._geometry import ARMS, Geometry
from ._kernels import kernel_input, kernels
from ._pose import Pose
from ._types import BoolArray, FloatArray

if TYPE_CHECKING:  # the kernels' signatures; at run time, stand-ins until the first call loads them (_kernels)
    from ._compiled import inverse_batch_solve, inverse_closed, inverse_newton
else:
    inverse_batch_solve, inverse_closed, inverse_newton = kernels(
        __name__, "inverse_batch_solve", "inverse_closed", "inverse_newton")

__all__ = ["IKSolution", "inverse", "inverse_batch"]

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
        rod_mm = 1000.0 * float(l2[arm])
        # format_apart: with one decimal, 140.04 mm needed of a 140.0 mm rod would read "needs 140.0, has 140.0".
        if nearest[arm] > l2[arm]:
            need, has = format_apart(1000.0 * float(nearest[arm]), rod_mm)
            reason = f"rod too short (needs {need} mm from crank tip circle, has {has} mm)"
        elif farthest[arm] < l2[arm]:
            reach, has = format_apart(1000.0 * float(farthest[arm]), rod_mm)
            reason = f"rod too long (joint is at most {reach} mm from crank tip circle, rod is {has} mm)"
        elif theta1[arm] > hi:
            angle, limit = format_apart(math.degrees(theta1[arm]), math.degrees(hi))
            reason = f"drive limit ({angle}° > {limit}°)"
        elif theta1[arm] < lo:
            angle, limit = format_apart(math.degrees(theta1[arm]), math.degrees(lo))
            reason = f"drive limit ({angle}° < {limit}°)"
        elif not math.isfinite(theta1[arm]):
            # |K/ρ| a rounding error beyond 1 at the very edge of the workspace.
            reason = "at the edge of its workspace (crank and rod aligned)"
        else:
            continue
        arms.append(arm)
        reasons.append(f"arm {arm}: {reason}")
    if arms:
        raise UnreachablePose(tuple(arms), tuple(reasons))


def _raise_unreachable(geometry: Geometry, pose: Pose) -> NoReturn:
    """Raise UnreachablePose for a pose the closed form refused, naming every arm that fails and why."""
    a, b, c = (geometry._plane_map @ pose._flat + geometry._plane_offset).reshape(3, ARMS)
    joints, _ = inverse_batch(geometry, pose.xyzrpy()[None])
    _unreachable(geometry, a, b, c, joints[0, :, 0])
    raise AssertionError("an arm the closed form cannot solve must be unreachable")  # pragma: no cover


def inverse(geometry: Geometry, pose: Pose, seed: Any = None, *, tol: float = 1e-12) -> IKSolution:
    """Joint angles of every arm for a platform pose.

    Parameters
    ----------
    geometry : Geometry
    pose : Pose
        Platform pose in the base frame U0.
    seed : array_like, shape (6, 3), optional
        Joints [θ_i1, θ_i2, θ_i3] (radians) of a nearby pose, typically the previous control tick's.
        With a seed, Newton–Raphson on each arm's three equations (compiled, arm by arm: on six
        elements that is far faster than numpy) runs until the error left is below ``tol``; without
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
    joints = np.empty((ARMS, 3))
    if seed is not None:
        # A fresh contiguous float64 copy: the compiled solver's signature takes exactly that.
        seed_array = np.array(seed, dtype=np.float64)
        if seed_array.shape != (ARMS, 3):
            raise PoseError(f"seed must have shape ({ARMS}, 3), got {seed_array.shape}")
        iterations = inverse_newton(geometry._plane_map, geometry._plane_offset, geometry._arm_params,
                                    geometry.drive_limits, pose._flat, seed_array, 1e-4 * tol,
                                    _MAX_NEWTON_ITERATIONS, joints)
        if iterations >= 0:
            return IKSolution(joints[:, 0], joints, iterations)
    if inverse_closed(geometry._plane_map, geometry._plane_offset, geometry._arm_params, geometry.drive_limits,
                      pose._flat, joints) >= 0:
        _raise_unreachable(geometry, pose)
    return IKSolution(joints[:, 0], joints, 0)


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
    joints, reachable, _ = _inverse_batch(geometry, checked_poses(xyzrpy), 0.0)
    return joints, reachable


def checked_poses(xyzrpy: Any) -> FloatArray:
    """``xyzrpy`` as a float array of shape (N, 6), finite; PoseError otherwise."""
    return checked_rows(xyzrpy, "xyzrpy", 6)


def checked_rows(values: Any, name: str, width: int) -> FloatArray:
    """``values`` as a float array of shape (N, width), finite; PoseError naming ``name`` otherwise."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != width:
        raise PoseError(f"{name} must have shape (N, {width}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise PoseError(f"{name} must be finite")
    return array


def _inverse_batch(
    geometry: Geometry, poses: FloatArray, inv_bound_sq: float
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """The batch kernel: joints, reachable, and (for ``inv_bound_sq`` > 0) the conditioning certificate."""
    joints = np.empty((len(poses), ARMS, 3))
    reachable = np.empty(len(poses), dtype=np.bool_)
    certified = np.empty(len(poses), dtype=np.bool_)
    inverse_batch_solve(geometry._plane_map, geometry._plane_offset, geometry._arm_params, geometry.drive_limits,
                        geometry._fk_params, geometry._inv_mean_radius, inv_bound_sq, kernel_input(poses), joints,
                        reachable, certified)
    return joints, reachable, certified
