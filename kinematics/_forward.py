"""Forward kinematics: the platform pose from the six drive angles, by Newton–Raphson from a seed pose."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import ForwardKinematicsDiverged, PoseError
from ._pose import Pose, rotation_from_rpy
from ._types import FloatArray

if TYPE_CHECKING:
    from ._geometry import Geometry

__all__ = ["FKSolution", "crank_tips", "forward"]

# Index permutations for a row-wise cross product (a × b)_k = a_{k+1} b_{k+2} − a_{k+2} b_{k+1}.
_NEXT = np.array([1, 2, 0])
_PREV = np.array([2, 0, 1])


@dataclass(frozen=True, slots=True)
class FKSolution:
    """Result of :func:`forward`.

    Attributes
    ----------
    pose : Pose
        Platform pose in U0.
    iterations : int
        Newton steps taken (0 when the seed already satisfied the tolerance).
    residual : float
        Largest rod-length error ``max_i | |W_i − C_i| − l2_i |`` at ``pose``, metres.
    """

    pose: Pose
    iterations: int
    residual: float


def crank_tips(geometry: Geometry, drive_angles: FloatArray) -> FloatArray:
    """Crank tip positions C_i = D_i + l1_i (cos θ_i1 u_i + sin θ_i1 z) in U0.

    Parameters
    ----------
    geometry : Geometry
    drive_angles : ndarray, shape (..., 6)
        θ_i1, radians.

    Returns
    -------
    ndarray, shape (..., 6, 3)
        Metres, in U0.
    """
    l1 = geometry.crank_length
    tips = geometry.drive_positions + (l1 * np.cos(drive_angles))[..., None] * geometry.crank_u
    tips[..., 2] += l1 * np.sin(drive_angles)
    return tips


def _rate_matrix(pitch: float, yaw: float) -> FloatArray:
    """E with ω = E · d(roll, pitch, yaw)/dt, ω in U0, for R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def forward(
    geometry: Geometry,
    drive_angles: Any,
    seed: Pose,
    *,
    tol: float = 1e-12,
    max_iterations: int = 25,
    max_distance: float = 0.020,
    max_angle: float = math.radians(10.0),
) -> FKSolution:
    """Platform pose for six drive angles, by Newton–Raphson on the six rod-length constraints.

    Unknowns are (x, y, z, roll, pitch, yaw); constraint i is ``(|W_i − C_i|² − l2_i²) / 2 = 0`` with
    W_i = P + M p_i and C_i the crank tip; its gradient is ``[n_i, (M p_i × n_i) E]`` with
    n_i = W_i − C_i and E the roll-pitch-yaw rate matrix, so each step is one 6×6 solve.

    Parameters
    ----------
    geometry : Geometry
    drive_angles : array_like, shape (6,)
        θ_i1, radians.
    seed : Pose
        Starting pose, normally the last measured one. The robot has several assembly modes for the
        same drive angles; the seed picks which one is meant.
    tol : float
        Convergence tolerance on every rod-length error, metres.
    max_iterations : int
        Newton steps allowed before giving up.
    max_distance, max_angle : float
        Largest accepted distance (metres) and rotation angle (radians) between ``seed`` and the
        solution; a solution farther away is another assembly mode and is refused.

    Returns
    -------
    FKSolution

    Raises
    ------
    ForwardKinematicsDiverged
        If it does not converge within ``max_iterations``, or converges farther from ``seed`` than
        ``max_distance`` / ``max_angle``. It never returns a pose it has not verified.
    PoseError
        If ``drive_angles`` does not have shape (6,) or is not finite.
    """
    theta = np.asarray(drive_angles, dtype=np.float64)
    if theta.shape != (6,) or not np.isfinite(theta).all():
        raise PoseError(f"drive_angles must be 6 finite angles, got {theta!r}")
    tips = crank_tips(geometry, theta)
    half_rod_sq = 0.5 * geometry.rod_length**2
    # The constraint is in m² / 2; dividing by l2 turns the test into one on the rod-length error (m).
    scaled_tol = tol * float(geometry.rod_length.min())
    platform_joints_t = geometry.platform_joints.T
    q = seed.xyzrpy()  # position and rpy below are views of it, updated in place
    position, rpy = q[:3], q[3:]
    rotation = seed.rotation
    jac = np.empty((6, 6))
    iterations = 0
    while True:
        arms = rotation @ platform_joints_t  # (3, 6): M p_i as columns
        rel = arms.T + (position - tips)  # n_i = W_i − C_i, (6, 3)
        constraint = 0.5 * (rel * rel).sum(axis=1) - half_rod_sq
        largest = abs(constraint).max()
        if largest <= scaled_tol:
            break
        if iterations == max_iterations or largest != largest:  # NaN: the iterate left all reason
            residual = float(np.abs(np.sqrt(2.0 * (constraint + half_rod_sq)) - geometry.rod_length).max())
            raise ForwardKinematicsDiverged(
                f"forward kinematics did not converge in {iterations} iterations "
                f"(largest rod-length error {1000.0 * residual:.3g} mm)", iterations, residual)
        jac[:, :3] = rel
        moment = arms.T[:, _NEXT] * rel[:, _PREV] - arms.T[:, _PREV] * rel[:, _NEXT]  # M p_i × n_i
        np.matmul(moment, _rate_matrix(float(rpy[1]), float(rpy[2])), out=jac[:, 3:])
        try:
            q -= np.linalg.solve(jac, constraint)
        except np.linalg.LinAlgError as exc:
            raise ForwardKinematicsDiverged(
                f"forward kinematics hit a singular pose after {iterations} iterations", iterations,
                float("nan")) from exc
        rotation = rotation_from_rpy(*rpy.tolist())
        iterations += 1
    residual = float(np.abs(np.sqrt(2.0 * (constraint + half_rod_sq)) - geometry.rod_length).max())
    distance = math.dist(position, seed.position)
    # Angle of the relative rotation Mseedᵀ M, from its trace; clipped against rounding.
    cos_angle = 0.5 * (float(np.einsum("ij,ij->", seed.rotation, rotation)) - 1.0)
    angle = math.acos(min(1.0, max(-1.0, cos_angle)))
    if distance > max_distance or angle > max_angle:
        raise ForwardKinematicsDiverged(
            f"forward kinematics converged {1000.0 * distance:.1f} mm and {math.degrees(angle):.1f}° from its seed "
            f"(bounds {1000.0 * max_distance:.1f} mm, {math.degrees(max_angle):.1f}°): another assembly mode",
            iterations, residual)
    return FKSolution(Pose.from_xyzrpy(*q.tolist()), iterations, residual)
