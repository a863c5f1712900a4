"""The velocity Jacobian (platform twist → drive rates) and a unit-consistent conditioning measure."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ._errors import PoseError
from ._geometry import ARMS, Geometry
from ._inverse import _inverse_batch, checked_poses, checked_rows, inverse, inverse_batch
from ._kernels import kernel_input, kernels
from ._pose import Pose
from ._types import BoolArray, FloatArray

if TYPE_CHECKING:  # the kernels' signatures; at run time, stand-ins until the first call loads them (_kernels)
    from ._compiled import certify_solve, displaced_batch_solve, jacobians_solve
else:
    certify_solve, displaced_batch_solve, jacobians_solve = kernels(
        __name__, "certify_solve", "displaced_batch_solve", "jacobians_solve")

__all__ = [
    "condition_number",
    "condition_numbers",
    "inverse_batch_conditioned",
    "inverse_displaced_conditioned",
    "jacobian",
    "well_conditioned",
]

# Above this bound the Cholesky certificate (``_compiled._certified``) is not used: its shift would be too small
# against rounding.
_CERTIFIABLE_CONDITION = 1e4


def _jacobians(geometry: Geometry, poses: FloatArray, theta: FloatArray) -> FloatArray:
    """:func:`jacobian` of poses (N, 6) at their drive angles (N, 6), as a stack (N, 6, 6)."""
    result = np.empty((len(poses), ARMS, 6))
    jacobians_solve(geometry._fk_params, kernel_input(poses), kernel_input(theta), result)
    return result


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
    result: FloatArray = _jacobians(geometry, pose.xyzrpy()[None], theta[None])[0]
    return result


def _normal_matrices(geometry: Geometry, poses: FloatArray, theta: FloatArray) -> FloatArray:
    """JᵀJ (N, 6, 6) of the Jacobians with ω scaled to joint speed, for poses (N, 6) and drive angles (N, 6);
    NaN where a Jacobian is not finite."""
    scaled = _jacobians(geometry, poses, theta)
    scaled[:, :, 3:] *= geometry._inv_mean_radius
    with np.errstate(invalid="ignore", over="ignore"):
        normal: FloatArray = np.matmul(scaled.transpose(0, 2, 1), scaled)
    normal[~np.isfinite(scaled).all(axis=(1, 2))] = np.nan
    return normal


def _conditions(normal: FloatArray) -> FloatArray:
    """2-norm condition numbers from a stack of :func:`_normal_matrices`; inf where not finite or singular."""
    finite: BoolArray = np.isfinite(normal[:, 0, 0])
    # Squared singular values as the eigenvalues of JᵀJ: a third cheaper than an SVD for a stack of 6×6, and
    # the squaring costs precision only where the number is beyond 1e6 anyway (then it may come out inf).
    squared = np.linalg.eigvalsh(np.where(finite[:, None, None], normal, 0.0))  # (N, 6), ascending
    with np.errstate(divide="ignore", invalid="ignore"):
        result: FloatArray = np.where(finite & (squared[:, 0] > 0.0), np.sqrt(squared[:, -1] / squared[:, 0]), np.inf)
    return result


def _inv_bound_sq(bound: float) -> float:
    """What the kernels take for the certificate's bound: 1/bound², or 0 (no certificate) where it cannot hold.

    The certificate: for positive semi-definite A = JᵀJ, λmax ≤ trace(A), so if A − (trace(A) / bound²)·I is
    positive definite (its Cholesky factorisation succeeds) then λmin > λmax / bound², that is κ < bound, with no
    eigenvalue computed. As trace(A) ≤ 6·λmax it settles every κ below bound/√6 and maybe more. Cholesky's
    rounding, about 6·ε·‖A‖, must stay far below the shift ‖A‖/bound² for the proof to hold.
    """
    return 1.0 / (bound * bound) if 1.0 <= bound <= _CERTIFIABLE_CONDITION else 0.0


def _reaches(theta: FloatArray) -> BoolArray:
    """Where every arm of a pose reaches (its drive angles (N, 6) are finite), drive limits aside."""
    reaches: BoolArray = np.asarray(np.isfinite(theta).all(axis=1))
    return reaches


def _settle(geometry: Geometry, poses: FloatArray, theta: FloatArray, certified: BoolArray, bound: float) -> BoolArray:
    """κ ≤ bound per pose: the certificate where it holds, the number where it does not (and the pose reaches)."""
    result = certified.copy()
    open_ = np.flatnonzero(_reaches(theta) & ~certified)
    if open_.size:
        result[open_] = _conditions(_normal_matrices(geometry, poses[open_], theta[open_])) <= bound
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
    theta = inverse(geometry, pose).drive_angles
    return float(_conditions(_normal_matrices(geometry, pose.xyzrpy()[None], theta[None]))[0])


def condition_numbers(geometry: Geometry, xyzrpy: Any, joints: Any = None) -> FloatArray:
    """:func:`condition_number` of many poses at once, fully vectorised.

    Parameters
    ----------
    geometry : Geometry
    xyzrpy : array_like, shape (N, 6)
        Poses as [x, y, z, roll, pitch, yaw], metres and radians, in U0.
    joints : array_like, shape (N, 6, 3), optional
        The poses' joints as returned by :func:`inverse_batch`, when the caller already has them; only
        ``joints[..., 0]`` (the drive angles) is used. Computed with :func:`inverse_batch` if omitted.

    Returns
    -------
    ndarray, shape (N,)
        Condition numbers (≥ 1); ``inf`` where the Jacobian is singular or infinite, NaN where an arm
        cannot reach. A pose that reaches but passes a drive limit still gets its number: ask
        :func:`inverse_batch` for reachability.

    Raises
    ------
    PoseError
        If ``xyzrpy`` does not have shape (N, 6) or is not finite, or ``joints`` does not match it.
    """
    poses, theta, reaches = _reaching(geometry, xyzrpy, joints)
    result = np.full(len(poses), np.nan)
    if reaches.any():
        result[reaches] = _conditions(_normal_matrices(geometry, poses[reaches], theta[reaches]))
    return result


def well_conditioned(geometry: Geometry, xyzrpy: Any, max_condition: float, joints: Any = None) -> BoolArray:
    """``condition_numbers(geometry, xyzrpy, joints) <= max_condition``, without every number where it can.

    Each pose is first tried with a Cholesky certificate (see ``_inv_bound_sq``), several times cheaper than the
    eigenvalues; only the poses it does not settle get their number computed. Arguments and errors as
    :func:`condition_numbers`.

    Returns
    -------
    ndarray of bool, shape (N,)
        False where the number is above ``max_condition``, infinite, or NaN (an arm cannot reach).
    """
    poses, theta, reaches = _reaching(geometry, xyzrpy, joints)
    certified = np.zeros(len(poses), dtype=np.bool_)
    inv_bound_sq = _inv_bound_sq(max_condition)
    if inv_bound_sq > 0.0 and reaches.any():
        index = np.flatnonzero(reaches)
        found = np.empty(len(index), dtype=np.bool_)
        certify_solve(geometry._fk_params, geometry._inv_mean_radius, inv_bound_sq, kernel_input(poses[index]),
                      kernel_input(theta[index]), found)
        certified[index] = found
    return _settle(geometry, poses, theta, certified, max_condition)


def inverse_batch_conditioned(
    geometry: Geometry, xyzrpy: Any, max_condition: float
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """:func:`inverse_batch` and :func:`well_conditioned` of the same poses, in one pass over them.

    What a path check needs: the closed form and the conditioning certificate run in one compiled loop, which
    lets go of the GIL (a planner in a worker thread leaves the control thread free meanwhile).

    Returns
    -------
    joints, reachable : as :func:`inverse_batch`
    well_conditioned : ndarray of bool, shape (N,)
        As :func:`well_conditioned`: False where an arm cannot reach or the condition number is above
        ``max_condition``. A pose past a drive limit (not reachable) still gets its answer.

    Raises
    ------
    PoseError
        If ``xyzrpy`` does not have shape (N, 6) or is not finite.
    """
    poses = checked_poses(xyzrpy)
    joints, reachable, certified = _inverse_batch(geometry, poses, _inv_bound_sq(max_condition))
    return joints, reachable, _settle(geometry, poses, joints[..., 0], certified, max_condition)


def inverse_displaced_conditioned(
    geometry: Geometry, start: Pose, translations: Any, rotvecs: Any, max_condition: float
) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray]:
    """:func:`inverse_batch_conditioned` of the poses reached from ``start`` by moving it: P_k = P + t_k and
    R_k = Exp(v_k)·R, that is its origin translated by ``translations[k]`` (m) and the platform turned by the
    rotation vector ``rotvecs[k]`` (rad), both in the base frame.

    A path planner's samples in the form it has them: no rotation matrices or angles to build first, and one
    compiled pass that lets go of the GIL.

    Returns
    -------
    xyzrpy : ndarray, shape (N, 6)
        The poses, [x, y, z, roll, pitch, yaw].
    joints, reachable, well_conditioned : as :func:`inverse_batch_conditioned`

    Raises
    ------
    PoseError
        If ``translations`` or ``rotvecs`` is not (N, 3) and finite, or their lengths differ.
    """
    moves = [kernel_input(checked_rows(values, name, 3))
             for name, values in (("translations", translations), ("rotvecs", rotvecs))]
    if len(moves[0]) != len(moves[1]):
        raise PoseError(f"translations and rotvecs differ in length: {len(moves[0])} and {len(moves[1])}")
    count = len(moves[0])
    poses = np.empty((count, 6))
    joints = np.empty((count, ARMS, 3))
    reachable = np.empty(count, dtype=np.bool_)
    certified = np.empty(count, dtype=np.bool_)
    displaced_batch_solve(geometry._plane_map, geometry._plane_offset, geometry._arm_params, geometry.drive_limits,
                          geometry._fk_params, geometry._inv_mean_radius, _inv_bound_sq(max_condition), start._flat,
                          moves[0], moves[1], poses, joints, reachable, certified)
    return poses, joints, reachable, _settle(geometry, poses, joints[..., 0], certified, max_condition)


def _reaching(geometry: Geometry, xyzrpy: Any, joints: Any) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Checked poses (N, 6), their drive angles (N, 6), and where every arm reaches (N,)."""
    poses = checked_poses(xyzrpy)
    if joints is None:
        joint_array, _ = inverse_batch(geometry, poses)
    else:
        joint_array = np.asarray(joints, dtype=np.float64)
        if joint_array.shape != (len(poses), ARMS, 3):
            raise PoseError(f"joints must have shape ({len(poses)}, {ARMS}, 3), got {joint_array.shape}")
    theta = joint_array[..., 0]
    return poses, theta, _reaches(theta)
