"""Forward kinematics: the platform pose from the six drive angles, by Newton–Raphson from a seed pose."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import ForwardKinematicsDiverged, KinematicsError, PoseError, format_apart
from ._kernels import FORWARD_CONVERGED, FORWARD_FAR, kernels
from ._pose import Pose
from ._types import FloatArray

if TYPE_CHECKING:  # the kernel's signature; at run time, a stand-in until the first call loads it (_kernels)
    from ._compiled import forward_solve
    from ._geometry import Geometry
else:
    (forward_solve,) = kernels(__name__, "forward_solve")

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
    # A fresh contiguous float64 copy: the compiled solver's signature takes exactly that.
    theta = np.array(drive_angles, dtype=np.float64)
    if theta.shape != (6,):
        raise PoseError(f"drive_angles must be 6 finite angles, got {theta!r}")
    out = np.empty(17)
    # The constraint is in m² / 2; times the shortest rod it bounds the rod-length error (m) by tol.
    try:
        status, iterations, residual = forward_solve(
            geometry._fk_params, theta, seed.rpy, seed._flat, tol * geometry._shortest_rod, max_iterations,
            max_distance, max_angle, out)
    except np.linalg.LinAlgError:
        raise ForwardKinematicsDiverged("forward kinematics hit a singular pose", 0, float("nan")) from None
    if status != FORWARD_CONVERGED:
        raise _failure(status, theta, iterations, residual, out, max_distance, max_angle)
    out.flags.writeable = False  # the pose's arrays are views of it, read-only like every Pose's
    return FKSolution(Pose._from_buffer(out), iterations, residual)


def _failure(status: int, theta: FloatArray, iterations: int, residual: float, out: FloatArray,
             max_distance: float, max_angle: float) -> KinematicsError:
    # Checked here, off the fast path: non-finite angles make the solver diverge at once.
    if not np.isfinite(theta).all():
        return PoseError(f"drive_angles must be 6 finite angles, got {theta!r}")
    if status == FORWARD_FAR:
        distance, angle = float(out[15]), float(out[16])
        # Apart, each from its bound: only one of them exceeds it, and the other may be just below.
        far, far_bound = format_apart(1000.0 * distance, 1000.0 * max_distance)
        turned, turned_bound = format_apart(math.degrees(angle), math.degrees(max_angle))
        return ForwardKinematicsDiverged(
            f"forward kinematics converged {far} mm and {turned}° from its seed "
            f"(bounds {far_bound} mm, {turned_bound}°): another assembly mode",
            iterations, residual)
    return ForwardKinematicsDiverged(
        f"forward kinematics did not converge in {iterations} iterations "
        f"(largest rod-length error {1000.0 * residual:.3g} mm)", iterations, residual)
