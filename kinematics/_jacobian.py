"""The velocity Jacobian (platform twist → drive rates) and a unit-consistent conditioning measure."""

from __future__ import annotations

import numpy as np

from ._forward import crank_tips
from ._geometry import Geometry
from ._inverse import inverse
from ._pose import Pose
from ._types import FloatArray

__all__ = ["condition_number", "jacobian"]


def jacobian(geometry: Geometry, pose: Pose) -> FloatArray:
    """Drive rates from platform twist: ``dθ/dt = J @ [v, ω]``.

    Differentiating arm i's rod constraint ``|W_i − C_i|² = l2_i²`` gives
    ``n_i · (v + ω × M p_i) = dθ_i1/dt · (n_i · t_i)`` with n_i = W_i − C_i and t_i = ∂C_i/∂θ_i1, so row i
    is ``[n_iᵀ, (M p_i × n_i)ᵀ] / (n_i · t_i)``.

    Parameters
    ----------
    geometry : Geometry
    pose : Pose
        Platform pose in U0.

    Returns
    -------
    ndarray, shape (6, 6)
        Columns 0–2 act on v, the velocity of the platform frame's origin in U0 (m/s); columns 3–5 on
        ω, the platform's angular velocity in U0 (rad/s). Rows are drive rates (rad/s). A row is
        infinite where a rod is perpendicular to its crank tip's path (the drive cannot move it).

    Raises
    ------
    UnreachablePose
        If the pose is unreachable (see :func:`kinematics.inverse`).
    """
    theta = inverse(geometry, pose).drive_angles
    tips = crank_tips(geometry, theta)
    arms = geometry.platform_joints @ pose.rotation.T
    rel = arms + pose.position - tips
    l1 = geometry.crank_length
    tangent = (-l1 * np.sin(theta))[:, None] * geometry.crank_u
    tangent[:, 2] = l1 * np.cos(theta)
    along = np.einsum("ij,ij->i", rel, tangent)
    rows = np.hstack((rel, np.cross(arms, rel)))
    with np.errstate(divide="ignore", invalid="ignore"):
        result: FloatArray = rows / along[:, None]
    return result


def condition_number(geometry: Geometry, pose: Pose) -> float:
    """2-norm condition number of :func:`jacobian`, ≥ 1; large means near a singular pose.

    Linear and angular velocity have different units, so ω is first scaled by the mean platform
    radius (it becomes the tangential speed of the platform joints, m/s): the number then does not
    depend on whether lengths are in metres or millimetres.

    Returns
    -------
    float
        ``inf`` where the Jacobian is singular or infinite.

    Raises
    ------
    UnreachablePose
        If the pose is unreachable.
    """
    matrix = jacobian(geometry, pose).copy()
    if not np.isfinite(matrix).all():
        return float("inf")
    matrix[:, 3:] /= float(np.mean(geometry.platform_radius))
    return float(np.linalg.cond(matrix))
