"""Forward kinematics: the platform pose from the six drive angles, by Newton–Raphson from a seed pose."""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg.lapack import dgesv

from ._errors import ForwardKinematicsDiverged, PoseError
from ._pose import Pose, _rotation_entries
from ._types import FloatArray

if TYPE_CHECKING:
    from ._geometry import Geometry

__all__ = ["FKSolution", "crank_tips", "forward"]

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
    angles = theta.tolist()
    if theta.shape != (6,) or not all(map(math.isfinite, angles)):
        raise PoseError(f"drive_angles must be 6 finite angles, got {theta!r}")
    # Scalar math throughout, arm by arm: on six elements numpy's per-call overhead would cost several
    # times the arithmetic. Only the 6×6 solve goes to LAPACK.
    cos, sin = math.cos, math.sin
    arms = []
    for (px, py, dx, dy, dz, ux, uy, l1, l2, half_rod_sq), angle in zip(geometry._fk_floats, angles, strict=True):
        reach = l1 * cos(angle)
        arms.append((px, py, dx + reach * ux, dy + reach * uy, dz + l1 * sin(angle), l2, half_rod_sq))
    # The constraint is in m² / 2; dividing by l2 turns the test into one on the rod-length error (m).
    scaled_tol = tol * geometry._shortest_rod
    x, y, z = seed_position = seed.position.tolist()
    roll, pitch, yaw = seed.rpy.tolist()
    iterations = 0
    while True:
        r00, r01, _, r10, r11, _, r20, r21, _ = rotation = _rotation_entries(roll, pitch, yaw)
        cp, sp, cy, sy = cos(pitch), sin(pitch), cos(yaw), sin(yaw)
        constraint: list[float] = []
        rows: list[tuple[float, ...]] = []
        for px, py, tip_x, tip_y, tip_z, _, half_rod_sq in arms:
            mx, my, mz = r00 * px + r01 * py, r10 * px + r11 * py, r20 * px + r21 * py  # M p_i (p_i has z = 0)
            nx, ny, nz = mx + x - tip_x, my + y - tip_y, mz + z - tip_z  # n_i = W_i − C_i
            constraint.append(0.5 * (nx * nx + ny * ny + nz * nz) - half_rod_sq)
            kx, ky, kz = my * nz - mz * ny, mz * nx - mx * nz, mx * ny - my * nx  # M p_i × n_i
            # Row i of the gradient: [n_i, (M p_i × n_i) E], E the roll-pitch-yaw rate matrix.
            rows.append((nx, ny, nz, (kx * cy + ky * sy) * cp - kz * sp, ky * cy - kx * sy, kz))
        largest = max(map(abs, constraint))
        if largest <= scaled_tol:
            break
        if iterations == max_iterations or largest != largest:  # NaN: the iterate left all reason
            residual = _residual(arms, constraint)
            raise ForwardKinematicsDiverged(
                f"forward kinematics did not converge in {iterations} iterations "
                f"(largest rod-length error {1000.0 * residual:.3g} mm)", iterations, residual)
        # LAPACK's gesv straight from the lists: numpy.linalg.solve's argument handling costs more than the solve.
        _, _, step, info = dgesv(rows, constraint)
        if info != 0:
            raise ForwardKinematicsDiverged(
                f"forward kinematics hit a singular pose after {iterations} iterations", iterations, float("nan"))
        dx, dy, dz, droll, dpitch, dyaw = step.tolist()
        x, y, z, roll, pitch, yaw = x - dx, y - dy, z - dz, roll - droll, pitch - dpitch, yaw - dyaw
        iterations += 1
    residual = _residual(arms, constraint)
    distance = math.dist((x, y, z), seed_position)
    # Angle of the relative rotation Mseedᵀ M, from its trace; clipped against rounding.
    cos_angle = 0.5 * (sum(map(operator.mul, seed.rotation.ravel().tolist(), rotation)) - 1.0)
    angle = math.acos(min(1.0, max(-1.0, cos_angle)))
    if distance > max_distance or angle > max_angle:
        raise ForwardKinematicsDiverged(
            f"forward kinematics converged {1000.0 * distance:.1f} mm and {math.degrees(angle):.1f}° from its seed "
            f"(bounds {1000.0 * max_distance:.1f} mm, {math.degrees(max_angle):.1f}°): another assembly mode",
            iterations, residual)
    return FKSolution(Pose.from_xyzrpy(x, y, z, roll, pitch, yaw), iterations, residual)


def _residual(arms: Sequence[tuple[float, ...]], constraint: list[float]) -> float:
    """Largest rod-length error in metres, from the constraints (|n_i|² − l2_i²)/2."""
    return max(abs(math.sqrt(max(2.0 * (value + arm[6]), 0.0)) - arm[5])
               for arm, value in zip(arms, constraint, strict=True))
