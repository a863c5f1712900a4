"""The per-call solvers, compiled by numba: forward Newton, the closed form, warm Newton and the batch.

Why compiled: on six arms every numpy call costs more than its arithmetic, and in scalar CPython each
arm-step of Newton costs ~0.7 µs of interpreter time; the benchmark's targets (docs/performance.md) leave
a few microseconds per call. The kernels are the same scalar loops the Python code had, compiled once
per install (``cache=True``: numba keeps the machine code beside this file, or under ``NUMBA_CACHE_DIR``)
and eagerly, at import, from explicit signatures: a control tick never waits for the compiler. This module is
imported at the first solve, not with the package (``_kernels`` says how and why).

Conventions: kernels take the geometry's packed parameter arrays (see ``Geometry``) and the pose's flat
``[R row-major (9), P (3)]`` buffer, write results into arrays the caller allocates, and report failure
by return code. The Python functions in ``_forward`` and ``_inverse`` check arguments and raise the
public exceptions; nothing here raises for bad numbers (numba's numpy error model: 1/0 is inf, not
ZeroDivisionError), except LAPACK's singular-matrix ``numpy.linalg.LinAlgError`` in :func:`forward_solve`.

Why one file, past the project's 400 lines or so: numba's cache checks a kernel against the source of
the file that defines it and nothing else (a hash of that file, numba 0.68), while the inline helpers are
compiled into every kernel that calls them. Split into helpers, inverse and forward kernels, a helper changed
alone left the kernels of the other files running their old machine code from the cache, with no miss and no
warning: a wrong result until that cache was cleared (tried; the split cost nothing in start-up or per-call time).
So a kernel and every helper it calls stay here; the three status codes from ``_kernels`` are the one thing
compiled in from elsewhere (clear the cache if they ever change).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numba import types

from ._kernels import FORWARD_CONVERGED, FORWARD_DIVERGED, FORWARD_FAR, kernel_input
from ._types import BoolArray, FloatArray

__all__ = [
    "FORWARD_CONVERGED",
    "FORWARD_DIVERGED",
    "FORWARD_FAR",
    "certify_solve",
    "displaced_batch_solve",
    "forward_solve",
    "inverse_batch_solve",
    "inverse_closed",
    "inverse_newton",
    "jacobians_solve",
    "kernel_input",
    "pose_buffer",
    "rotations_solve",
]

_F = TypeVar("_F", bound=Callable[..., Any])

_vector = types.Array(types.float64, 1, "C")
_matrix = types.Array(types.float64, 2, "C")
_stack = types.Array(types.float64, 3, "C")
_flags = types.Array(types.boolean, 1, "C")
# Geometry's and Pose's arrays are read-only, which numba types apart from writable ones.
_vector_ro = types.Array(types.float64, 1, "C", readonly=True)
_matrix_ro = types.Array(types.float64, 2, "C", readonly=True)

_tuple: Any = types.Tuple  # a class numba leaves unannotated, which mypy --strict would not let us call

_PI = math.pi
_TWO_PI = 2.0 * math.pi


def _compile(signature: Any, *, nogil: bool = False) -> Callable[[_F], _F]:
    """numba.njit with a signature (compiled at import), cached on disk where numba can write.

    ``nogil`` only for the batch kernels, which the planner calls off the control core's thread: there, letting go
    of the GIL lets the core run during the batch. A per-tick kernel keeps it, since taking it back after a call
    could mean waiting for another thread's switch interval inside a tick.
    """

    def decorate(function: _F) -> _F:
        options: dict[str, Any] = {"error_model": "numpy", "nogil": nogil}
        try:
            compiled = numba.njit(signature, cache=True, **options)(function)
        except RuntimeError:  # numba has nowhere to write its cache: compile in this process only
            compiled = numba.njit(signature, **options)(function)
        return cast(_F, compiled)

    return decorate


def _inline(function: _F) -> _F:
    """A helper the kernels call; compiled into each caller, not on its own."""
    return cast(_F, numba.njit(inline="always", error_model="numpy")(function))


@_inline
def _plane(plane_map: FloatArray, plane_offset: FloatArray, flat: FloatArray, arm: int) -> tuple[float, float, float]:
    """Arm ``arm``'s platform joint in its crank frame, (a, b, c) = rows arm, 6 + arm, 12 + arm of the map."""
    a, b, c = plane_offset[arm], plane_offset[6 + arm], plane_offset[12 + arm]
    for col in range(12):
        value = flat[col]
        a += plane_map[arm, col] * value
        b += plane_map[6 + arm, col] * value
        c += plane_map[12 + arm, col] * value
    return a, b, c


@_inline
def _closed_arm(a: float, b: float, c: float, params: FloatArray) -> tuple[float, float, float]:
    """One arm's closed form (see ``_inverse``); θ1 wrapped into [−π, π]; NaN everywhere if it cannot reach.

    From (a − l1 cos θ1)² + (c − l1 sin θ1)² = (l2 cos θ3)² = l2² − b²:
    a cos θ1 + c sin θ1 = K = (ρ² + l1² − l2² + b²) / (2 l1), with ρ = |(a, c)|, so
    θ1 = atan2(c, a) + branch · acos(K/ρ); the rod's in-plane direction seen from the crank gives
    θ2 = atan2(−branch · √(ρ² − K²), K − l1) without cos θ1 and sin θ1.
    """
    l1, l2, l1_sq_minus_l2_sq, two_l1, branch = params[0], params[1], params[2], params[3], params[4]
    rho_sq = a * a + c * c
    k = (rho_sq + b * b + l1_sq_minus_l2_sq) / two_l1
    gap = rho_sq - k * k  # ρ² − K²: the arm reaches iff |K/ρ| ≤ 1
    if not (gap >= 0.0 and rho_sq > 0.0):
        return math.nan, math.nan, math.nan
    # Clamped: at |K/ρ| = 1, rounding can put the quotient a hair beyond 1 while ρ² − K² is still ≥ 0.
    ratio = min(1.0, max(-1.0, k / math.sqrt(rho_sq)))
    theta1 = math.atan2(c, a) + branch * math.acos(ratio)
    if theta1 > _PI:  # atan2 ± acos is in [−2π, 2π]: one turn off at most
        theta1 -= _TWO_PI
    elif theta1 < -_PI:
        theta1 += _TWO_PI
    return theta1, math.atan2(-branch * math.sqrt(gap), k - l1), math.asin(b / l2)


@_inline
def _crank_tip(fk_params: FloatArray, arm: int, theta: float) -> tuple[float, float, float]:
    """Crank tip C_i = D_i + l1 (cos θ u_i + sin θ z) of arm ``arm`` at drive angle ``theta``."""
    reach = fk_params[arm, 7] * math.cos(theta)
    return (fk_params[arm, 2] + reach * fk_params[arm, 5], fk_params[arm, 3] + reach * fk_params[arm, 6],
            fk_params[arm, 4] + fk_params[arm, 7] * math.sin(theta))


@_inline
def _rotation(roll: float, pitch: float, yaw: float, out: FloatArray) -> None:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), row-major, into out[0:9]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0], out[1], out[2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    out[3], out[4], out[5] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    out[6], out[7], out[8] = -sp, cp * sr, cp * cr


@_compile(types.void(types.float64, types.float64, types.float64, types.float64, types.float64, types.float64,
                     _vector))
def pose_buffer(x: float, y: float, z: float, roll: float, pitch: float, yaw: float, out: FloatArray) -> None:
    """A pose as ``Pose`` keeps it, [R row-major (9), P (3), roll, pitch, yaw], into out[0:15].

    The same layout as the first 15 entries :func:`forward_solve` writes.
    """
    _rotation(roll, pitch, yaw, out)
    out[9], out[10], out[11], out[12], out[13], out[14] = x, y, z, roll, pitch, yaw


@_compile(types.void(_matrix, _matrix))
def rotations_solve(rpy: FloatArray, out: FloatArray) -> None:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) for (N, 3) angles, row-major, into ``out`` (N, 9)."""
    for n in range(rpy.shape[0]):
        _rotation(rpy[n, 0], rpy[n, 1], rpy[n, 2], out[n])


@_compile(types.int64(_matrix_ro, _vector_ro, _matrix_ro, _vector_ro, _vector_ro, _matrix))
def inverse_closed(
    plane_map: FloatArray, plane_offset: FloatArray, arm_params: FloatArray, limits: FloatArray,
    flat: FloatArray, joints: FloatArray,
) -> int:
    """The closed form for one pose into ``joints`` (6, 3); −1, or the first arm that fails (reach or limit)."""
    lo, hi = limits[0], limits[1]
    for arm in range(6):
        a, b, c = _plane(plane_map, plane_offset, flat, arm)
        theta1, theta2, theta3 = _closed_arm(a, b, c, arm_params[arm])
        if not lo <= theta1 <= hi:  # NaN too
            return arm
        joints[arm, 0], joints[arm, 1], joints[arm, 2] = theta1, theta2, theta3
    return -1


@_compile(types.int64(_matrix_ro, _vector_ro, _matrix_ro, _vector_ro, _vector_ro, _matrix, types.float64,
                      types.int64, _matrix))
def inverse_newton(
    plane_map: FloatArray, plane_offset: FloatArray, arm_params: FloatArray, limits: FloatArray,
    flat: FloatArray, seed: FloatArray, stop_sq: float, max_iterations: int, joints: FloatArray,
) -> int:
    """Newton–Raphson from ``seed`` (6, 3) on each arm's equations into ``joints``; the most steps, or −1.

    −1 means the result must not be trusted (no convergence, a singular or huge step, another branch,
    a folded rod or a drive limit): the caller falls back to the closed form, which names the cause.

    The Jacobian of (a, b, c) in (θ1, θ2, θ3) is block-triangular (b depends on θ3 alone), so each step
    solves for δθ3 first and then the 2×2 crank-plane block by Cramer's rule: the exact Newton step
    without a general 3×3 solve. An arm stops once its step δ has δ² ≤ ``stop_sq``.
    """
    lo, hi = limits[0], limits[1]
    most = 0
    for arm in range(6):
        a, b, c = _plane(plane_map, plane_offset, flat, arm)
        l1, l2, branch = arm_params[arm, 0], arm_params[arm, 1], arm_params[arm, 4]
        t1, t2, t3 = seed[arm, 0], seed[arm, 1], seed[arm, 2]
        c1 = s1 = c3 = 0.0
        converged = 0
        for iteration in range(1, max_iterations + 1):
            c1, s1 = math.cos(t1), math.sin(t1)
            cs, ss = math.cos(t1 + t2), math.sin(t1 + t2)
            c3, s3 = math.cos(t3), math.sin(t3)
            projected = l2 * c3
            rod_b = l2 * s3
            sin2 = ss * c1 - cs * s1  # zero only at a singular step: inf, then NaN, caught below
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
            step_sq = d1 * d1 + d2 * d2 + d3 * d3
            if step_sq <= stop_sq:
                converged = iteration
                break
            if not step_sq < 1.0:  # also NaN: far from the seed, let the closed form decide
                return -1
        if converged == 0:
            return -1
        # Newton may land on the other crank branch or fold the rod (cos θ3 < 0): both satisfy the
        # equations but are not how the robot is built. The sign test is the closed form's branch choice.
        if branch * (c * c1 - a * s1) >= 0.0 or c3 <= 0.0 or not lo <= t1 <= hi:
            return -1
        most = max(most, converged)
        joints[arm, 0], joints[arm, 1], joints[arm, 2] = t1, t2, t3
    return most


@_inline
def _jacobian_rows(
    fk_params: FloatArray, pose: FloatArray, rot: FloatArray, theta: FloatArray, out: FloatArray
) -> None:
    """The velocity Jacobian (see ``_jacobian.jacobian``) of one pose [x, y, z, …] with rotation ``rot`` (9,)
    at drive angles ``theta`` (6,), into ``out`` (6, 6): row i is ``[n_iᵀ, (M p_i × n_i)ᵀ] / (n_i · t_i)``,
    infinite or NaN where n_i · t_i = 0 (a rod perpendicular to its crank tip's path), NaN for a NaN angle."""
    for arm in range(6):
        px, py = fk_params[arm, 0], fk_params[arm, 1]
        mx, my, mz = rot[0] * px + rot[1] * py, rot[3] * px + rot[4] * py, rot[6] * px + rot[7] * py
        tip_x, tip_y, tip_z = _crank_tip(fk_params, arm, theta[arm])
        nx, ny, nz = mx + pose[0] - tip_x, my + pose[1] - tip_y, mz + pose[2] - tip_z
        # t_i = ∂C_i/∂θ_i1 = l1 (−sin θ u_i + cos θ z)
        l1, cos_t, sin_t = fk_params[arm, 7], math.cos(theta[arm]), math.sin(theta[arm])
        scale = 1.0 / (l1 * (cos_t * nz - sin_t * (nx * fk_params[arm, 5] + ny * fk_params[arm, 6])))
        row = out[arm]
        row[0], row[1], row[2] = nx * scale, ny * scale, nz * scale
        row[3] = (my * nz - mz * ny) * scale
        row[4] = (mz * nx - mx * nz) * scale
        row[5] = (mx * ny - my * nx) * scale


@_inline
def _certified(jac: FloatArray, inv_radius: float, inv_bound_sq: float, normal: FloatArray) -> bool:
    """Whether the Cholesky certificate proves κ < bound for one Jacobian (6, 6) (see ``_jacobian._inv_bound_sq``).

    A = JᵀJ with the ω columns scaled by ``inv_radius``, built into ``normal`` (6, 6); then A − trace(A)·I/bound²
    is factorised in place, and the answer is whether every pivot is positive (NaN is not: a Jacobian that is not
    finite is never certified). Written out because numba's ``np.linalg.cholesky`` raises on the first matrix
    that is not positive definite and allocates per call; here a "no" is an answer, not an error.
    """
    for i in range(6):
        scale_i = inv_radius if i >= 3 else 1.0
        for j in range(i + 1):
            scale = scale_i * (inv_radius if j >= 3 else 1.0)
            total = 0.0
            for arm in range(6):
                total += jac[arm, i] * jac[arm, j]
            normal[i, j] = total * scale
    shift = 0.0
    for i in range(6):
        shift += normal[i, i]
    shift *= inv_bound_sq
    for j in range(6):
        pivot = normal[j, j] - shift
        for k in range(j):
            pivot -= normal[j, k] * normal[j, k]
        if not pivot > 0.0:
            return False
        pivot = math.sqrt(pivot)
        normal[j, j] = pivot
        for i in range(j + 1, 6):
            value = normal[i, j]
            for k in range(j):
                value -= normal[i, k] * normal[j, k]
            normal[i, j] = value / pivot
    return True


@_inline
def _solve_pose(
    plane_map: FloatArray, plane_offset: FloatArray, arm_params: FloatArray, limits: FloatArray, fk_params: FloatArray,
    inv_radius: float, inv_bound_sq: float, pose: FloatArray, flat: FloatArray, joints: FloatArray, jac: FloatArray,
    normal: FloatArray,
) -> tuple[bool, bool]:
    """The closed form for one pose (``pose`` [x, y, z, …], ``flat`` its [R, P]) into ``joints`` (6, 3), then the
    certificate where every arm reaches and ``inv_bound_sq`` > 0: (reachable, certified)."""
    lo, hi = limits[0], limits[1]
    every = True
    reaches = True
    for arm in range(6):
        a, b, c = _plane(plane_map, plane_offset, flat, arm)
        theta1, theta2, theta3 = _closed_arm(a, b, c, arm_params[arm])
        joints[arm, 0], joints[arm, 1], joints[arm, 2] = theta1, theta2, theta3
        if not lo <= theta1 <= hi:  # NaN too
            every = False
        if theta1 != theta1:
            reaches = False
    if not (reaches and inv_bound_sq > 0.0):
        return every, False
    _jacobian_rows(fk_params, pose, flat, joints[:, 0], jac)
    return every, _certified(jac, inv_radius, inv_bound_sq, normal)


@_compile(types.void(_matrix_ro, _vector_ro, _matrix_ro, _vector_ro, _matrix_ro, types.float64, types.float64,
                     _matrix, _stack, _flags, _flags), nogil=True)
def inverse_batch_solve(
    plane_map: FloatArray, plane_offset: FloatArray, arm_params: FloatArray, limits: FloatArray,
    fk_params: FloatArray, inv_radius: float, inv_bound_sq: float,
    poses: FloatArray, joints: FloatArray, reachable: BoolArray, certified: BoolArray,
) -> None:
    """The closed form for (N, 6) poses [x, y, z, roll, pitch, yaw] into ``joints`` (N, 6, 3) and ``reachable``,
    and, where every arm reaches (drive limits aside) and ``inv_bound_sq`` (1/bound²) is positive, the conditioning
    certificate of :func:`_certified` into ``certified`` (False where not tried). ``fk_params`` as in
    :func:`forward_solve`; ``inv_radius`` is 1 / the mean platform radius.
    """
    flat = np.empty(12)
    jac = np.empty((6, 6))
    normal = np.empty((6, 6))
    for n in range(poses.shape[0]):
        _rotation(poses[n, 3], poses[n, 4], poses[n, 5], flat)
        flat[9], flat[10], flat[11] = poses[n, 0], poses[n, 1], poses[n, 2]
        reachable[n], certified[n] = _solve_pose(plane_map, plane_offset, arm_params, limits, fk_params, inv_radius,
                                                 inv_bound_sq, poses[n], flat, joints[n], jac, normal)


@_compile(types.void(_matrix_ro, _vector_ro, _matrix_ro, _vector_ro, _matrix_ro, types.float64, types.float64,
                     _vector_ro, _matrix, _matrix, _matrix, _stack, _flags, _flags), nogil=True)
def displaced_batch_solve(
    plane_map: FloatArray, plane_offset: FloatArray, arm_params: FloatArray, limits: FloatArray,
    fk_params: FloatArray, inv_radius: float, inv_bound_sq: float, start: FloatArray,
    translations: FloatArray, rotvecs: FloatArray,
    poses: FloatArray, joints: FloatArray, reachable: BoolArray, certified: BoolArray,
) -> None:
    """:func:`inverse_batch_solve` for the poses P = P0 + t, R = Exp(v)·R0 reached from ``start`` ([R0 (9), P0 (3)])
    by translations t (N, 3) and base-frame rotation vectors v (N, 3); the poses go into ``poses`` (N, 6) as
    [x, y, z, roll, pitch, yaw] (R = Rz(yaw)·Ry(pitch)·Rx(roll)).

    Exp is Rodrigues' formula, written out because scipy cannot be called from here; ``Trajectory.sample`` has the
    same formula for single poses, and the tests hold the two to each other.
    """
    flat = np.empty(12)
    jac = np.empty((6, 6))
    normal = np.empty((6, 6))
    turn = np.empty(9)
    for n in range(translations.shape[0]):
        vx, vy, vz = rotvecs[n, 0], rotvecs[n, 1], rotvecs[n, 2]
        theta_sq = vx * vx + vy * vy + vz * vz
        if theta_sq < 1e-24:
            a, b = 1.0, 0.5
        else:
            theta = math.sqrt(theta_sq)
            a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta_sq
        turn[0], turn[1], turn[2] = 1.0 - b * (vy * vy + vz * vz), b * vx * vy - a * vz, b * vx * vz + a * vy
        turn[3], turn[4], turn[5] = b * vx * vy + a * vz, 1.0 - b * (vx * vx + vz * vz), b * vy * vz - a * vx
        turn[6], turn[7], turn[8] = b * vx * vz - a * vy, b * vy * vz + a * vx, 1.0 - b * (vx * vx + vy * vy)
        for row in range(3):
            for col in range(3):
                flat[3 * row + col] = (turn[3 * row] * start[col] + turn[3 * row + 1] * start[3 + col]
                                       + turn[3 * row + 2] * start[6 + col])
        for k in range(3):
            flat[9 + k] = start[9 + k] + translations[n, k]
        pose = poses[n]
        pose[0], pose[1], pose[2] = flat[9], flat[10], flat[11]
        # The read-back of R = Rz(yaw)·Ry(pitch)·Rx(roll), as in ``Pose``.
        pose[3] = math.atan2(flat[7], flat[8])
        pose[4] = -math.asin(min(1.0, max(-1.0, flat[6])))
        pose[5] = math.atan2(flat[3], flat[0])
        reachable[n], certified[n] = _solve_pose(plane_map, plane_offset, arm_params, limits, fk_params, inv_radius,
                                                 inv_bound_sq, pose, flat, joints[n], jac, normal)


@_compile(types.void(_matrix_ro, types.float64, types.float64, _matrix, _matrix, _flags), nogil=True)
def certify_solve(
    fk_params: FloatArray, inv_radius: float, inv_bound_sq: float, poses: FloatArray, theta: FloatArray,
    certified: BoolArray,
) -> None:
    """The conditioning certificate of :func:`_certified` for (N, 6) poses at their drive angles (N, 6)."""
    rot = np.empty(9)
    jac = np.empty((6, 6))
    normal = np.empty((6, 6))
    for n in range(poses.shape[0]):
        _rotation(poses[n, 3], poses[n, 4], poses[n, 5], rot)
        _jacobian_rows(fk_params, poses[n], rot, theta[n], jac)
        certified[n] = _certified(jac, inv_radius, inv_bound_sq, normal)


@_compile(types.void(_matrix_ro, _matrix, _matrix, _stack), nogil=True)
def jacobians_solve(fk_params: FloatArray, poses: FloatArray, theta: FloatArray, out: FloatArray) -> None:
    """The velocity Jacobians of :func:`_jacobian_rows` for (N, 6) poses at their drive angles (N, 6), into
    ``out`` (N, 6, 6). ``fk_params`` as in :func:`forward_solve`."""
    rot = np.empty(9)
    for n in range(poses.shape[0]):
        _rotation(poses[n, 3], poses[n, 4], poses[n, 5], rot)
        _jacobian_rows(fk_params, poses[n], rot, theta[n], out[n])


@_compile(_tuple((types.int64, types.int64, types.float64))(
    _matrix_ro, _vector, _vector_ro, _vector_ro, types.float64, types.int64, types.float64, types.float64, _vector))
def forward_solve(
    fk_params: FloatArray, theta: FloatArray, seed_rpy: FloatArray, seed_flat: FloatArray, tol: float,
    max_iterations: int, max_distance: float, max_angle: float, out: FloatArray,
) -> tuple[int, int, float]:
    """Newton–Raphson on the six rod constraints from the seed pose; (status, steps, largest rod error in m).

    ``fk_params`` rows are (p_x, p_y, D_x, D_y, D_z, u_x, u_y, l1, l2, l2²/2) per arm; ``tol`` bounds every
    constraint (|n_i|² − l2_i²)/2 (m²/2). Status is FORWARD_DIVERGED when it did not converge (NaN, or
    ``max_iterations`` steps), FORWARD_FAR when it converged farther from the seed than ``max_distance`` (m)
    or ``max_angle`` (rad). ``out`` (17,) gets the last iterate as [R row-major (9), P (3), roll, pitch, yaw,
    distance from the seed (m), angle of Mseedᵀ M (rad)].

    Constraint i is ``(|W_i − C_i|² − l2_i²) / 2`` with W_i = P + M p_i and C_i the crank tip; its gradient
    is ``[n_i, (M p_i × n_i) E]`` with n_i = W_i − C_i and E the roll-pitch-yaw rate matrix.
    """
    tips = np.empty((6, 3))
    for arm in range(6):
        tips[arm, 0], tips[arm, 1], tips[arm, 2] = _crank_tip(fk_params, arm, theta[arm])
    x, y, z = seed_flat[9], seed_flat[10], seed_flat[11]
    roll, pitch, yaw = seed_rpy[0], seed_rpy[1], seed_rpy[2]
    gradient = np.empty((6, 6))
    constraint = np.empty(6)
    steps = 0
    status = FORWARD_CONVERGED
    while True:
        _rotation(roll, pitch, yaw, out)
        r00, r01, r10, r11, r20, r21 = out[0], out[1], out[3], out[4], out[6], out[7]
        cp, sp, cy, sy = math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
        largest = 0.0
        for arm in range(6):
            px, py = fk_params[arm, 0], fk_params[arm, 1]
            mx, my, mz = r00 * px + r01 * py, r10 * px + r11 * py, r20 * px + r21 * py  # M p_i (p_i has z = 0)
            nx, ny, nz = mx + x - tips[arm, 0], my + y - tips[arm, 1], mz + z - tips[arm, 2]  # n_i = W_i − C_i
            value = 0.5 * (nx * nx + ny * ny + nz * nz) - fk_params[arm, 9]
            constraint[arm] = value
            if abs(value) > largest or value != value:  # once NaN, it stays NaN
                largest = abs(value)
            kx, ky, kz = my * nz - mz * ny, mz * nx - mx * nz, mx * ny - my * nx  # M p_i × n_i
            gradient[arm, 0], gradient[arm, 1], gradient[arm, 2] = nx, ny, nz
            gradient[arm, 3] = (kx * cy + ky * sy) * cp - kz * sp
            gradient[arm, 4] = ky * cy - kx * sy
            gradient[arm, 5] = kz
        if largest <= tol:
            break
        if steps == max_iterations or largest != largest:
            status = FORWARD_DIVERGED
            break
        step = np.linalg.solve(gradient, constraint)
        x, y, z = x - step[0], y - step[1], z - step[2]
        roll, pitch, yaw = roll - step[3], pitch - step[4], yaw - step[5]
        steps += 1
    out[9], out[10], out[11], out[12], out[13], out[14] = x, y, z, roll, pitch, yaw
    dx, dy, dz = x - seed_flat[9], y - seed_flat[10], z - seed_flat[11]
    out[15] = math.sqrt(dx * dx + dy * dy + dz * dz)
    trace = 0.0
    for entry in range(9):
        trace += seed_flat[entry] * out[entry]
    out[16] = math.acos(min(1.0, max(-1.0, 0.5 * (trace - 1.0))))  # clipped against rounding
    residual = 0.0
    for arm in range(6):
        error = abs(math.sqrt(max(2.0 * (constraint[arm] + fk_params[arm, 9]), 0.0)) - fk_params[arm, 8])
        if error > residual or error != error:
            residual = error
    if status == FORWARD_CONVERGED and (out[15] > max_distance or out[16] > max_angle):
        status = FORWARD_FAR
    return status, steps, residual
